//! Time integration: a second-order kick–drift–kick (velocity-Verlet) scheme with one force
//! evaluation per step, split into the phases a cell actor runs.
//!
//! With rates `a_n = (dv/dt, dρ/dt, de/dt)` from the previous force pass, one step of size `dt`:
//!
//! 1. [`Stepper::kick_drift`]: `q½ = q_n + dt/2 a_n` (q = v, ρ, e), `x_{n+1} = x_n + dt v½`, and
//!    the predicted `q_{n+1}^p = q½ + dt/2 a_n` on which the new rates are evaluated;
//! 2. [`Stepper::update_state`]: EOS (p, c) and smoothing length `h = η (m/ρ)^(1/D)`; bad
//!    states are reported with particle and step;
//! 3. [`Stepper::prepare_neighbours`]: the pair list is reused while every particle stays
//!    within its skin, otherwise rebuilt (and particles re-sorted by cell);
//! 4. [`Stepper::compute_rates`]: (second order: gradient pass) then the force pass over own
//!    pairs and halo pairs, plus walls;
//! 5. [`Stepper::kick`]: `q_{n+1} = q½ + dt/2 a_{n+1}` for v and ρ, the compatible energy
//!    update below for e, then the state phase again.
//!
//! **Energy.** The pair rates conserve `Σ m (e + v²/2)` at the velocities they were evaluated
//! with: per force pass `Σ_i m_i S_i = 0` for `S_i = de_i/dt + v_i^eval·a_i^pair` (the
//! energy flux into particle i, `Σ_j F_ij·v*_ij / m_i` for CSPH). Integrating `de/dt` with
//! the kick, as the velocity is integrated, leaves the step's kinetic-energy change
//! `v̄·(v_{n+1} − v_n)`, `v̄ = (v_n + v_{n+1})/2`, unmatched by the heating the rates were
//! evaluated with (first order in the predicted velocity's error): Sod drifted by 9e-6, a
//! jet by 6e-3. The compatible update (Caramana et al., J. Comput. Phys. 146 (1998) 227;
//! Owen, Int. J. Numer. Meth. Fluids 75 (2014) 749, for SPH) charges each particle exactly
//! the work the step did on its velocity:
//!
//! ```text
//! e_{n+1} = e_n + dt/2 (S^n + S^{n+1}) − v̄·(v_{n+1} − v_n) − (φ(x_{n+1}) − φ(x_n))
//! ```
//!
//! (φ: the walls' potential per unit mass; the barrier's own integration error, the
//! difference between its work and −Δφ, is charged to e as well), so `Σ m (e + v²/2 + φ)` changes by
//! `dt/2 Σ m (S^n + S^{n+1}) = 0`: exact to round-off whatever the step. It is split between
//! the two kicks with no extra storage: after the kick `de/dt` is stored relative to the
//! end-of-step velocity (`S − v_{n+1}·a_pair`), and `e½` holds the part known at phase 1
//! (it migrates with a particle as before). Where the step's kinetic-energy error exceeds
//! what a particle holds (a cold particle struck hard in its first step, a fast one in a
//! wall's barrier), the update is held at an admissible floor ([`COMPATIBLE_FLOOR`]) and
//! counted ([`StepperStats::energy_floored`]); conservation is then only as good as the drift.
//! Inside a barrier the wall's step limit keeps its integration error below the particle's
//! energy ([`Wall::max_dt`]), so a cold stream meets the floor only beyond Mach ~10⁴ (the
//! Mach-775 wall shock: none, drift 5e-15; it met it twice, drift 5e-5, without the limit).
//!
//! The time step is `dt = cfl · min_i min(h_i / v_sig,i, sqrt(h_i/|a_i|), ρ_i/|dρ_i/dt|, e_i/|de_i/dt|)`
//! (the energy term only while e falls) and the walls' own limit ([`Wall::max_dt`]).
//!
//! In this single-cell driver the halo holds the periodic images; a cell actor of the runtime
//! calls the same phases with its neighbours' boundary particles as the halo.

use crate::Vector;
use crate::boundary::{Domain, Wall};
use crate::density::DensityUpdate;
use crate::eos::EosModel;
use crate::error::PhysicsError;
use crate::halo::Halo;
use crate::kernel::Kernel;
use crate::neighbour::CellList;
use crate::scheme::{self, PairScheme};
use crate::solid::{self, SolidTable};
use crate::store::Particles;
use nalgebra::Matrix3;

/// Where the step's pre-pass stands (see [`Stepper::forces_local`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Prepass {
    /// None this step, or the last one was consumed by a force pass.
    Stale,
    /// Own contributions in, external ones may follow.
    Open,
    /// Finished (matrices inverted, gradients corrected, images refreshed).
    Done,
}

/// Parameters of the integrator and the neighbour list.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct StepperConfig {
    /// `h = η (m/ρ)^(1/D)`.
    pub eta: f64,
    /// Courant number.
    pub cfl: f64,
    /// Neighbour-list skin as a fraction of h.
    pub skin: f64,
    /// Take the next step's size from the predicted state of this step (after the drift
    /// and the state phase, with the previous force pass's rates) instead of from the state
    /// at the end of the step: [`Stepper::step_predicting_dt`]. A runtime can then reduce the
    /// global minimum while the force pass runs, without a per-step barrier.
    pub pipelined_dt: bool,
    /// The frame the skin test measures displacements in ([`SkinFrame`]).
    pub skin_frame: SkinFrame,
    /// How the density evolves ([`DensityUpdate`]).
    pub density: DensityUpdate,
}

/// The frame in which the skin test measures how far particles have moved since the pair
/// list was built.
///
/// A pair missing from the list can only come within range by the *relative* displacement
/// of its two particles, and `|Δx_i − Δx_j| ≤ |Δx_i − U| + |Δx_j − U|` for any common vector
/// `U`. So the test may measure every displacement against one reference motion `U(t)`
/// shared by all particles (periodic images are translations and keep it; walls are
/// barriers on each particle, not pairs). [`SkinFrame::Lab`] takes `U = 0`;
/// [`SkinFrame::Moving`] tries both `U = 0` and `U = ∫ v_f dt`, with `v_f`, fixed at each
/// rebuild, the mid-range `(min + max)/2` of the particle velocities per component, and
/// keeps the list while either holds for every particle: a body in flight, or a flyer and
/// target closing on each other, then rebuilds on its internal motion, not on its speed,
/// and a few fast particles that skew the mid-range (a rebound off a wall) can never make
/// it rebuild more often than the lab frame. The tests return the frames that fail as a
/// mask ([`FRAMES_ALL`]: the list must be rebuilt), so a runtime combines its cells' masks
/// with a bitwise or, exactly.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum SkinFrame {
    /// Displacements in the lab frame (the classic Verlet test).
    Lab,
    /// Displacements relative to the mid-range velocity at the last rebuild.
    #[default]
    Moving,
}

/// Bit of the lab frame in a mask of failing skin-test frames.
pub const FRAME_LAB: u8 = 1;
/// Bit of the moving frame.
pub const FRAME_MOVING: u8 = 2;
/// Every frame fails: the pair list must be rebuilt.
pub const FRAMES_ALL: u8 = FRAME_LAB | FRAME_MOVING;

/// Component-wise mid-range `(min + max)/2` of velocities (zero for none): the reference
/// velocity of [`SkinFrame::Moving`]. Exact and order-free, so cells can combine their
/// ranges ([`velocity_range`]) into the same value for any decomposition.
pub fn mid_range<const D: usize>(lo: &Vector<D>, hi: &Vector<D>) -> Vector<D> {
    Vector::<D>::from_fn(|a, _| {
        let m = 0.5 * (lo[a] + hi[a]);
        if m.is_finite() { m } else { 0.0 }
    })
}

/// Component-wise (min, max) of velocities; (+∞, −∞) for none.
pub fn velocity_range<const D: usize>(v: &[Vector<D>]) -> (Vector<D>, Vector<D>) {
    let none = (
        Vector::<D>::repeat(f64::INFINITY),
        Vector::<D>::repeat(f64::NEG_INFINITY),
    );
    v.iter().fold(none, |(lo, hi), vi| (lo.inf(vi), hi.sup(vi)))
}

/// Counters of the work done (for benchmarks and reports).
#[derive(Clone, Copy, Debug, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct StepperStats {
    /// Steps taken.
    pub steps: u64,
    /// Pair-list rebuilds.
    pub rebuilds: u64,
    /// Own–own pairs in the current list.
    pub pairs: usize,
    /// Own–halo pairs in the current list.
    pub halo_pairs: usize,
    /// Particle-steps in which the compatible energy update was held at its admissible
    /// floor ([`COMPATIBLE_FLOOR`]); each breaks exact energy conservation by the energy it
    /// added.
    pub energy_floored: u64,
    /// Work the moving walls (pistons) did on the matter so far, `Σ m ∂φ/∂t dt` (J, or J per
    /// unit length/area in 2D/1D): the total energy is `E(0) + wall_work` to round-off.
    #[serde(default)]
    pub wall_work: f64,
}

/// Where the single-cell driver's steps spend their time, and how much pair work they do
/// (for the throughput benchmark; not checkpointed, not part of the results).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct StepProfile {
    /// Seconds in each phase of [`Stepper::step`], in the order of [`StepProfile::PHASES`].
    pub seconds: [f64; 6],
    /// Pair interactions evaluated by the force passes: pairs inside the kernel support,
    /// each counted once (own–own and own–image pairs).
    pub interactions: u64,
    /// Pairs of the list the force passes walked (inside the support or only within the
    /// skin).
    pub listed: u64,
}

impl StepProfile {
    /// Names of the phases: the half kick and drift; the two equation-of-state updates;
    /// the pair-list test and rebuild (or the refresh of periodic images); the pre-pass
    /// (gradients, correction matrices); the force pass; the closing half kick.
    pub const PHASES: [&'static str; 6] = ["drift", "state", "neighbours", "prepass", "forces", "kick"];
}

/// Seconds since `t`, and `t` reset to now.
#[inline]
fn lap(t: &mut std::time::Instant) -> f64 {
    let now = std::time::Instant::now();
    let s = (now - *t).as_secs_f64();
    *t = now;
    s
}

/// Owns the scratch of a time step (pair lists, periodic images, half-step values); the
/// particle state lives in [`Particles`].
pub struct Stepper<const D: usize, K: Kernel, S: PairScheme<D>> {
    /// Smoothing kernel.
    pub kernel: K,
    /// Pair interaction.
    pub scheme: S,
    /// Parameters.
    pub config: StepperConfig,
    /// Equation of state per material.
    pub eos: Vec<EosModel>,
    mats: scheme::MaterialTable,
    /// Simulation box and periodic axes.
    pub domain: Domain<D>,
    /// Rigid walls (at their positions of the current time).
    pub walls: Vec<Wall>,
    /// Each wall's mean velocity over the step in progress (empty when no wall moves).
    wall_step_u: Vec<f64>,
    /// The time the walls are placed for.
    time: f64,
    /// Counters.
    pub stats: StepperStats,
    /// Time per phase and pair work of the steps taken by [`Self::step`].
    pub profile: StepProfile,
    cells: CellList<D>,
    pairs: Vec<[u32; 2]>,
    ghost_pairs: Vec<[u32; 2]>,
    ghost_src: Vec<u32>,
    ghost_shift: Vec<Vector<D>>,
    ghosts: Halo<D>,
    x_build: Vec<Vector<D>>,
    h_build: Vec<f64>,
    need_rebuild: bool,
    /// Reference velocity of the skin test since the last build ([`SkinFrame`]).
    frame_v: Vector<D>,
    /// Reference displacement `∫ v_f dt` since the last build.
    frame_u: Vector<D>,
    /// The reference velocity the next build takes (set by a runtime; `None`: see
    /// [`Self::frame_from_particles`]).
    frame_next: Option<Vector<D>>,
    /// At a build without a given reference velocity, take the mid-range of the own
    /// particles' velocities (the single-cell driver); off, keep the previous one (a runtime,
    /// whose cells must share one frame, sets it with [`Self::set_frame_velocity`]).
    pub frame_from_particles: bool,
    /// Make periodic images locally (single-cell driver). The runtime turns this off and
    /// delivers images as halo particles.
    pub self_images: bool,
    prepass: Prepass,
    v_half: Vec<Vector<D>>,
    rho_half: Vec<f64>,
    e_half: Vec<f64>,
    /// Solid models per material (empty: a hydrodynamic scene, which runs no solid code).
    solids: SolidTable,
    s_half: Vec<Matrix3<f64>>,
    /// A split rebuild's first half was done on this many particles ([`Self::rebuild_start`]).
    split: Option<usize>,
    /// Particles failed so far (damage).
    pub failures: u64,
}

/// What a stepper carries from one step to the next besides the particles: the reference
/// state of its last pair-list build (from which the same list is made again), the skin
/// test's frame and its counters. A checkpoint stores it, so that a run continued from one
/// takes bitwise the steps the uninterrupted run takes ([`Stepper::build_state`],
/// [`Stepper::restore`]).
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct BuildState<const D: usize> {
    /// Positions at the last build, in store order (empty: no list, rebuild at once).
    #[serde(with = "crate::columns")]
    pub x: Vec<Vector<D>>,
    /// Smoothing lengths at the last build.
    #[serde(with = "crate::columns")]
    pub h: Vec<f64>,
    /// The skin test's reference velocity since the build.
    pub frame_v: Vector<D>,
    /// The skin test's reference displacement since the build.
    pub frame_u: Vector<D>,
    /// Counters.
    pub stats: StepperStats,
    /// Particles failed so far (damage).
    pub failures: u64,
}

/// The smoothing length the neighbour search's cells are sized for: the 90th percentile of
/// h, so that the cutoff of nine particles in ten fits one cell and a particle of the bulk
/// searches about the 27 cells around it, not the few largest h (the search treats those
/// separately), so a blast's hot centre does not make every cell hold ~20x more candidates.
/// (Twice the median, as before, made a uniform region's search scan ~5x the candidates.)
fn cell_h(h: &[f64]) -> f64 {
    let h_max = h.iter().cloned().fold(0.0, f64::max);
    if h.is_empty() {
        return h_max;
    }
    let mut hs = h.to_vec();
    let k = ((hs.len() * 9) / 10).min(hs.len() - 1);
    let (_, q, _) = hs.select_nth_unstable_by(k, f64::total_cmp);
    q.min(h_max)
}

/// The compatible energy update of [`Stepper::kick`] keeps at least this fraction of a
/// particle's predicted internal energy (for an EOS whose energy must stay positive). It
/// acts only where the kinetic-energy error of the step exceeds the particle's own internal
/// energy: a cold particle struck hard in its first step (a strong contact at t = 0, a
/// cold gas meeting a wall's barrier).
pub const COMPATIBLE_FLOOR: f64 = 0.5;

impl<const D: usize, K: Kernel, S: PairScheme<D>> Stepper<D, K, S> {
    /// A stepper for the given model set.
    pub fn new(
        kernel: K,
        scheme: S,
        config: StepperConfig,
        eos: Vec<EosModel>,
        domain: Domain<D>,
        walls: Vec<Wall>,
    ) -> Result<Self, PhysicsError> {
        if !(config.eta > 0.0 && config.cfl > 0.0 && config.cfl <= 1.0 && config.skin >= 0.0) {
            return Err(PhysicsError::Config(format!(
                "eta > 0, 0 < cfl <= 1, skin >= 0 required, got {config:?}"
            )));
        }
        if eos.is_empty() {
            return Err(PhysicsError::Config("at least one material is needed".into()));
        }
        let mut mats = scheme::MaterialTable::of(&eos);
        mats.kernel_sums = config.density == DensityUpdate::KernelSum;
        Ok(Self {
            kernel,
            scheme,
            config,
            eos,
            mats,
            domain,
            wall_step_u: Vec::new(),
            walls,
            time: 0.0,
            stats: StepperStats::default(),
            profile: StepProfile::default(),
            cells: CellList::new(),
            pairs: Vec::new(),
            ghost_pairs: Vec::new(),
            ghost_src: Vec::new(),
            ghost_shift: Vec::new(),
            ghosts: Halo::default(),
            x_build: Vec::new(),
            h_build: Vec::new(),
            need_rebuild: true,
            frame_v: Vector::zeros(),
            frame_u: Vector::zeros(),
            frame_next: None,
            frame_from_particles: true,
            self_images: true,
            prepass: Prepass::Stale,
            v_half: Vec::new(),
            rho_half: Vec::new(),
            e_half: Vec::new(),
            solids: Vec::new(),
            s_half: Vec::new(),
            split: None,
            failures: 0,
        })
    }

    /// Declares the solid models per material (index = material id, `None` for fluids). A
    /// table with no solid entry leaves the stepper hydrodynamic. Errors when the scheme has
    /// no contact solution for solids, or the table does not match the materials.
    pub fn with_solids(mut self, table: SolidTable) -> Result<Self, PhysicsError> {
        if !table.iter().flatten().any(|m| m.is_solid()) {
            self.solids = Vec::new();
            return Ok(self);
        }
        if !S::SOLIDS {
            return Err(PhysicsError::Config(format!(
                "method '{}' does not support strength or damage models (use a csph method)",
                self.scheme.name()
            )));
        }
        if table.len() != self.eos.len() {
            return Err(PhysicsError::Config(format!(
                "{} solid entries for {} materials",
                table.len(),
                self.eos.len()
            )));
        }
        for (k, m) in table.iter().enumerate() {
            let rule = m.and_then(|m| m.damage).and_then(|d| {
                use crate::damage::Damage;
                d.pair_rule()
            });
            self.mats.break_density[k] = rule.map_or(0.0, |r| r.fraction * r.rho_ref);
            self.mats.free_contact[k] = m.is_some_and(|m| m.free_contact);
        }
        self.solids = table;
        Ok(self)
    }

    /// Turns on Monaghan's artificial stress with coefficient `eps` (≥ 0; 0 = off) and initial
    /// particle spacing `dp` (solid scenes; no effect on fluids).
    pub fn with_artificial_stress(mut self, eps: f64, dp: f64) -> Result<Self, PhysicsError> {
        if !(eps.is_finite() && eps >= 0.0 && dp.is_finite() && dp > 0.0) {
            return Err(PhysicsError::Config(format!(
                "artificial stress needs eps >= 0 and a spacing > 0, got eps = {eps}, dp = {dp}"
            )));
        }
        self.mats.artificial_stress = eps;
        self.mats.artificial_stress_dp = dp;
        Ok(self)
    }

    /// Turns on the stiffness hourglass control of bonded solid pairs with coefficient `alpha`
    /// (≥ 0; 0 = off; no effect on fluids or materials without strength): see
    /// `scheme::solid` (Ganzenmüller, CMAME 286 (2015) 87). Call after [`Self::with_solids`].
    /// The reference positions are the positions at [`Self::initialise`] (a runtime records
    /// them in the store before distributing it, `SolidFields::enable_reference`). Periodic
    /// domains are refused (a wrapped particle's reference position is not wrapped).
    pub fn with_hourglass_stiffness(mut self, alpha: f64) -> Result<Self, PhysicsError> {
        if !(alpha.is_finite() && alpha >= 0.0) {
            return Err(PhysicsError::Config(format!(
                "hourglass stiffness needs alpha >= 0, got {alpha}"
            )));
        }
        if alpha == 0.0 || !self.has_solids() {
            self.mats.hourglass_stiffness = 0.0;
            return Ok(self);
        }
        if self.domain.any_periodic() {
            return Err(PhysicsError::Config(
                "hourglass stiffness is not available with periodic axes (images carry no reference positions)".into(),
            ));
        }
        self.fill_young_moduli();
        self.mats.hourglass_stiffness = alpha;
        Ok(self)
    }

    /// Turns on the stretch-following smoothing length of solids with strength, capped at
    /// `cap` (≥ 1; 1 = off): each such particle's `h = η (m/ρ)^{1/D}` is multiplied by
    /// `min(cap, max(1, λ_max / J^{1/D}))`, λ_max the largest principal stretch and J the
    /// volume ratio of its deformation gradient, fitted from the reference (initial) positions
    /// of its bonded neighbours as the hourglass control's is. A kernel sized by the density
    /// alone does not follow an isochoric stretch: the hoop-stretched rim of a Taylor bar's
    /// foot keeps its density while its hoop neighbours move out towards the support, where
    /// the pair force falls with the separation and the rim opens radial cracks (BENCHMARKS,
    /// "Taylor bar"). With `anisotropic`, the kernel is instead the ellipsoid
    /// `η (m/ρ)^{1/D} Σ_k min(cap, max(1, ν_k)) n_k n_kᵀ` of the particle's isochoric principal
    /// stretches ν_k (directions n_k): it widens only along the stretched directions, and `h`
    /// is its largest semi-axis factor (the same value as the spherical option's). Call after
    /// [`Self::with_solids`]; periodic domains are refused, as for the hourglass control.
    pub fn with_stretch_h(mut self, cap: f64, anisotropic: bool) -> Result<Self, PhysicsError> {
        if !(cap.is_finite() && cap >= 1.0) {
            return Err(PhysicsError::Config(format!(
                "the stretch-following smoothing length needs a cap >= 1, got {cap}"
            )));
        }
        if cap == 1.0 || !self.has_solids() {
            self.mats.stretch_h_cap = 1.0;
            return Ok(self);
        }
        if self.domain.any_periodic() {
            return Err(PhysicsError::Config(
                "the stretch-following smoothing length is not available with periodic axes (images carry no reference positions)".into(),
            ));
        }
        self.fill_young_moduli();
        self.mats.stretch_h_cap = cap;
        self.mats.stretch_anisotropic = anisotropic;
        self.mats.fit_eta = if anisotropic { self.config.eta } else { 0.0 };
        Ok(self)
    }

    /// Young's modulus of every material with strength (the hourglass springs' modulus; a
    /// nonzero one also marks the materials that enter the deformation-gradient fit).
    fn fill_young_moduli(&mut self) {
        for (k, m) in self.solids.iter().enumerate() {
            let g = m.and_then(|m| m.strength).map_or(0.0, |s| {
                use crate::strength::Strength;
                s.shear_modulus(&crate::strength::SolidState::default())
            });
            let bulk = self.eos[k].bulk_modulus().unwrap_or(0.0);
            self.mats.hourglass_modulus[k] = if g > 0.0 && bulk > 0.0 {
                9.0 * bulk * g / (3.0 * bulk + g)
            } else {
                0.0
            };
        }
    }

    /// Whether the scene declared solid models (the store then carries the solid block).
    pub fn has_solids(&self) -> bool {
        !self.solids.is_empty()
    }

    /// Per-material constants of the pair loop (pressure floors, shock slopes).
    pub fn materials(&self) -> &scheme::MaterialTable {
        &self.mats
    }

    /// Forces a pair-list rebuild at the next [`Self::prepare_neighbours`] (after particles were
    /// added or removed, e.g. by migration).
    pub fn invalidate(&mut self) {
        self.need_rebuild = true;
    }

    /// What the stepper carries to the next step besides the particles ([`BuildState`]).
    pub fn build_state(&self) -> BuildState<D> {
        let valid = !self.need_rebuild && self.split.is_none();
        BuildState {
            x: if valid { self.x_build.clone() } else { Vec::new() },
            h: if valid { self.h_build.clone() } else { Vec::new() },
            frame_v: self.frame_v,
            frame_u: self.frame_u,
            stats: self.stats,
            failures: self.failures,
        }
    }

    /// Continues from a [`BuildState`] on the particles `p` it was taken with (in the same
    /// store order, their rates those of the last force pass): the pair list and the
    /// periodic images are made again from the build's reference state, without sorting, so
    /// they are the list the stepper had, and the next step is the one it would have taken.
    /// A state without a list (or of another particle count) leaves a rebuild to the next step.
    pub fn restore(&mut self, p: &Particles<D>, s: &BuildState<D>) -> Result<(), PhysicsError> {
        self.stats = s.stats;
        self.failures = s.failures;
        self.split = None;
        self.frame_next = None;
        if s.x.len() != p.len() || s.h.len() != p.len() || p.is_empty() {
            self.need_rebuild = true;
            self.frame_v = s.frame_v;
            return Ok(());
        }
        // the build's positions in the build's (= the store's) order: the cell list and the
        // pairs of sort_and_pair's second build, made on the sorted positions
        let mut at_build = p.clone();
        at_build.x.clone_from(&s.x);
        at_build.h.clone_from(&s.h);
        let cell_size = self.reach_factor() * cell_h(&at_build.h);
        let neighbour_err = neighbour_error(self.stats.steps);
        let reach_factor = self.reach_factor();
        self.cells.build(&at_build.x, cell_size).map_err(neighbour_err)?;
        self.cells
            .pairs(&at_build.x, &at_build.h, reach_factor, 0.0, &mut self.pairs)
            .map_err(neighbour_error(self.stats.steps))?;
        if self.self_images && self.domain.any_periodic() {
            self.make_images(&at_build)?;
        } else {
            self.clear_images();
        }
        self.x_build.clone_from(&s.x);
        self.h_build.clone_from(&s.h);
        self.frame_v = s.frame_v;
        self.frame_u = s.frame_u;
        self.need_rebuild = false;
        self.stats.pairs = self.pairs.len();
        self.stats.halo_pairs = self.ghost_pairs.len();
        Ok(())
    }

    /// State, neighbours and rates at the initial instant (before the first step).
    pub fn initialise(&mut self, p: &mut Particles<D>) -> Result<(), PhysicsError> {
        for x in p.x.iter_mut() {
            self.domain.wrap(x);
        }
        self.update_state(p)?;
        if self.mats.needs_deformation_gradient()
            && let Some(sf) = p.solid.as_mut()
        {
            sf.enable_reference(&p.x);
            if self.mats.stretch_h_cap > 1.0 {
                sf.enable_stretch(self.mats.stretch_anisotropic, &p.h);
            }
        }
        self.need_rebuild = true;
        self.prepare_neighbours(p)?;
        self.compute_rates(p);
        Ok(())
    }

    /// One whole step of size `dt` (all phases).
    pub fn step(&mut self, p: &mut Particles<D>, dt: f64) -> Result<(), PhysicsError> {
        self.step_with(p, dt, false).map(|_| ())
    }

    /// One whole step of size `dt`, returning [`Self::max_dt`] of the predicted state (after
    /// the drift and the state phase, before the force pass): the next step's size under
    /// [`StepperConfig::pipelined_dt`]. The rates it uses are the previous force pass's.
    pub fn step_predicting_dt(&mut self, p: &mut Particles<D>, dt: f64) -> Result<(f64, usize), PhysicsError> {
        self.step_with(p, dt, true)
            .map(|next| next.unwrap_or((f64::INFINITY, 0)))
    }

    /// The phases of one step; with `predict`, [`Self::max_dt`] of the predicted state.
    fn step_with(
        &mut self,
        p: &mut Particles<D>,
        dt: f64,
        predict: bool,
    ) -> Result<Option<(f64, usize)>, PhysicsError> {
        let mut t = std::time::Instant::now();
        let mut sec = [0.0; 6];
        self.kick_drift(p, dt);
        sec[0] = lap(&mut t);
        self.update_state(p)?;
        let next = predict.then(|| self.max_dt(p));
        sec[1] = lap(&mut t);
        self.prepare_neighbours(p)?;
        sec[2] = lap(&mut t);
        if self.needs_prepass() {
            self.gradients_local(p);
        }
        sec[3] = lap(&mut t);
        self.forces_local(p);
        self.finish_forces(p);
        sec[4] = lap(&mut t);
        self.kick(p, dt);
        self.update_state(p)?;
        sec[5] = lap(&mut t);
        for (a, b) in self.profile.seconds.iter_mut().zip(sec) {
            *a += b;
        }
        self.stats.steps += 1;
        Ok(next)
    }

    /// Phase 1: half kick, drift, and prediction of the end-of-step state.
    pub fn kick_drift(&mut self, p: &mut Particles<D>, dt: f64) {
        let n = p.len();
        self.v_half.resize(n, Vector::zeros());
        self.rho_half.resize(n, 0.0);
        self.e_half.resize(n, 0.0);
        let half = 0.5 * dt;
        self.wall_step_u.clear();
        if self.walls.iter().any(|w| w.motion.moves()) {
            let (t0, t1) = (self.time, self.time + dt);
            self.wall_step_u.extend(
                self.walls
                    .iter()
                    .map(|w| (w.motion.displacement(t1) - w.motion.displacement(t0)) / dt),
            );
        }
        for i in 0..n {
            let a = p.dvdt[i];
            let v_half = p.v[i] + a * half;
            let rho_half = p.rho[i] + p.drhodt[i] * half;
            // the compatible energy update ([`Self::kick`]): what of e_{n+1} is known now
            let (a_wall, phi) = self.wall_field(&p.x[i]);
            let a_pair = a - a_wall;
            let e_part = p.e[i]
                + phi
                + half * (p.dedt[i] - half * a.dot(&a_pair) - v_half.dot(&a_wall))
                + 0.5 * half * half * a.norm_squared()
                + self.book_piston_work(&p.x[i], p.m[i], half);
            self.v_half[i] = v_half;
            self.rho_half[i] = rho_half;
            self.e_half[i] = e_part;
            p.x[i] += v_half * dt;
            self.domain.wrap(&mut p.x[i]);
            p.v[i] = v_half + a * half;
            p.rho[i] = rho_half + p.drhodt[i] * half;
            // predicted e on which the rates are evaluated
            p.e[i] += p.dedt[i] * dt;
        }
        if self.has_solids() {
            solid::kick_drift(&self.solids, p, &mut self.s_half, dt);
        }
        self.frame_u += self.frame_v * dt;
        let t = self.time + dt;
        self.set_time(t);
    }

    /// Phase 5: second half kick from the new rates.
    pub fn kick(&mut self, p: &mut Particles<D>, dt: f64) {
        let half = 0.5 * dt;
        for i in 0..p.len() {
            let a = p.dvdt[i];
            let v_half = self.v_half[i];
            // the velocity the force pass saw (the prediction of phase 1)
            let v_eval = p.v[i];
            let v_new = v_half + a * half;
            let (a_wall, phi) = self.wall_field(&p.x[i]);
            let a_pair = a - a_wall;
            let piston = self.book_piston_work(&p.x[i], p.m[i], half);
            let e_new = self.e_half[i] + piston - phi
                + half * (p.dedt[i] + (v_eval - v_half).dot(&a_pair) - v_half.dot(&a_wall))
                - 0.5 * half * half * a.norm_squared();
            let rho_new = self.rho_half[i] + p.drhodt[i] * half;
            let failed = p
                .solid
                .as_ref()
                .is_some_and(|sf| sf.failed.get(i).copied().unwrap_or(false));
            p.e[i] = self.admissible_energy(p.material[i] as usize, rho_new, e_new, p.e[i], failed);
            // the pair heating rate at the new velocity: S − v_{n+1}·a_pair
            p.dedt[i] += (v_eval - v_new).dot(&a_pair);
            p.v[i] = v_new;
            p.rho[i] = rho_new;
        }
        self.anchor_density(p);
        if self.has_solids() {
            self.failures += solid::kick(&self.solids, p, &self.s_half, dt) as u64;
        }
    }

    /// The compatible end-of-step energy `e_new` if the material can hold it, else a state
    /// it can: where the step's kinetic-energy error exceeds what the particle holds (a
    /// cold particle struck hard in its first step, a fast one meeting a wall's barrier),
    /// an EOS whose energy must stay positive keeps [`COMPATIBLE_FLOOR`] of the predicted
    /// energy `e_pred`, any other falls back to `e_pred` (a state its EOS accepted in this
    /// step's state phase) when `(ρ, e_new)` is outside its range. Each such particle-step
    /// is counted in [`StepperStats::energy_floored`] (a failed particle: outside
    /// [`crate::eos::EosModel::failed_state`]'s range): it breaks exact conservation by the energy it
    /// adds.
    #[inline]
    fn admissible_energy(&mut self, material: usize, rho: f64, e_new: f64, e_pred: f64, failed: bool) -> f64 {
        if e_new >= e_pred {
            return e_new;
        }
        let eos = &self.eos[material];
        let fallback = if eos.energy_must_stay_positive() {
            let floor = COMPATIBLE_FLOOR * e_pred;
            (e_new < floor).then_some(floor)
        } else {
            eos.state_of(rho, e_new, failed).is_err().then_some(e_pred)
        };
        match fallback {
            Some(e) => {
                self.stats.energy_floored += 1;
                e
            }
            None => e_new,
        }
    }

    /// The time the walls are placed for (advanced by each [`Self::kick_drift`]).
    pub fn time(&self) -> f64 {
        self.time
    }

    /// Sets the clock (a run continued from a checkpoint, a cell adopted or a step redone)
    /// and places the moving walls for it.
    pub fn set_time(&mut self, t: f64) {
        self.time = t;
        // a fixed wall stays where it is
        self.walls.iter_mut().for_each(|w| w.move_to(t));
    }

    /// The piston work per unit mass of half a step (`half` = dt/2) on a particle of mass `m`
    /// at `x`, booked in [`StepperStats::wall_work`]: `half · Σ_w Ū_w a_w(x)`, `Ū_w` the wall's
    /// mean velocity over the step (0 when no wall moves). Half of `Ū Δv_wall` at each kick is
    /// the piston's work of the step: the rest of the wall's kinetic-energy change,
    /// `(v̄ − Ū)·Δv_wall`, is what the compatible update matches with `−Δφ`, as for a wall at
    /// rest in the wall's frame (so a piston into matter at rest takes the steps of matter
    /// driven onto a wall).
    #[inline]
    fn book_piston_work(&mut self, x: &Vector<D>, m: f64, half: f64) -> f64 {
        if self.wall_step_u.is_empty() {
            return 0.0;
        }
        let power: f64 = self
            .walls
            .iter()
            .zip(&self.wall_step_u)
            .filter_map(|(w, u)| w.acceleration(x).map(|a| a * u))
            .sum();
        let w = half * power;
        self.stats.wall_work += m * w;
        w
    }

    /// The walls' acceleration and potential energy per unit mass at `x`.
    #[inline]
    fn wall_field(&self, x: &Vector<D>) -> (Vector<D>, f64) {
        let mut a = Vector::<D>::zeros();
        let mut phi = 0.0;
        for w in &self.walls {
            if let Some(aw) = w.acceleration(x) {
                a[w.axis] += aw;
                phi += w.potential(x);
            }
        }
        (a, phi)
    }

    /// Phase 2: pressure and sound speed from the EOS, smoothing length from the density.
    pub fn update_state(&mut self, p: &mut Particles<D>) -> Result<(), PhysicsError> {
        let step = self.stats.steps;
        let eta = self.config.eta;
        let solids = self.has_solids();
        if solids {
            p.enable_solid();
        }
        for i in 0..p.len() {
            let (rho, e) = (p.rho[i], p.e[i]);
            let bad = |what: String| PhysicsError::BadParticle {
                id: p.id[i],
                step,
                what,
            };
            if !(rho > 0.0 && rho.is_finite()) {
                return Err(bad(format!("density {rho:e} is not positive and finite")));
            }
            if !e.is_finite() || !p.x[i].iter().all(|c| c.is_finite()) || !p.v[i].iter().all(|c| c.is_finite()) {
                return Err(bad(format!(
                    "non-finite state: x = {:?}, v = {:?}, e = {e:e}",
                    p.x[i].as_slice(),
                    p.v[i].as_slice()
                )));
            }
            if let Some(k) = self.walls.iter().position(|w| w.crossed(&p.x[i])) {
                let w = &self.walls[k];
                return Err(bad(format!(
                    "crossed wall {k} (axis {}, plane at {:e}): x = {:?}, v = {:?}",
                    w.axis,
                    w.position,
                    p.x[i].as_slice(),
                    p.v[i].as_slice()
                )));
            }
            // failed matter carries no tension and stays in the EOS's range (damage module)
            let failed = solids && p.solid.as_ref().is_some_and(|sf| sf.failed[i]);
            let st = self.eos[p.material[i] as usize]
                .state_of(rho, e, failed)
                .map_err(|err| bad(err.to_string()))?;
            p.p[i] = st.p;
            p.c[i] = st.c;
            if solids {
                let (c_long, p_floor) = solid::solid_state_speed(&self.solids, p, i, st.c);
                p.c[i] = c_long;
                p.p[i] = st.p.max(p_floor);
            }
            let size = crate::kernel::particle_size::<D>(p.m[i] / rho);
            p.h[i] = eta * stretch_of(p, i) * size;
            if let Some(sf) = p.solid.as_mut()
                && let Some(t) = sf.stretch_tensor.get(i)
            {
                sf.kernel_h[i] = t * (eta * size);
            }
        }
        Ok(())
    }

    /// The skin test: true when some particle has moved (or its smoothing length grown) far
    /// enough that the pair list may miss a pair. With `d_i = |Δx_i − U|` the displacement
    /// since the build relative to the reference motion `U` of a [`SkinFrame`] and `σ` the
    /// skin, the list is valid while `d_i + (S/2)·max(0, h_i − h_i,build) ≤ (σ/2)·h_i,build`
    /// for every particle in one frame (then no pair can have entered the support `S h_ij`
    /// unseen).
    pub fn needs_rebuild(&self, p: &Particles<D>) -> bool {
        self.stale_frames(p) == FRAMES_ALL
    }

    /// The frames in which [`Self::needs_rebuild`]'s test fails for some own particle
    /// ([`FRAMES_ALL`] when the list is missing or out of date).
    pub fn stale_frames(&self, p: &Particles<D>) -> u8 {
        if self.need_rebuild || self.x_build.len() != p.len() {
            return FRAMES_ALL;
        }
        self.failing_frames(p, 0.0, false)
    }

    /// Phase 3: reuse the pair list while every particle is within its skin, else rebuild.
    /// Returns whether a rebuild happened. (A cell actor decides rebuilds collectively and
    /// calls [`Self::rebuild`] itself.)
    pub fn prepare_neighbours(&mut self, p: &mut Particles<D>) -> Result<bool, PhysicsError> {
        let rebuild = self.needs_rebuild(p);
        if rebuild {
            self.rebuild(p)?;
        } else {
            self.refresh_ghosts(p);
        }
        Ok(rebuild)
    }

    /// Copies the current state of the periodic images' sources into the images.
    pub fn refresh_ghosts(&mut self, p: &Particles<D>) {
        for k in 0..self.ghosts.len() {
            self.ghosts
                .refresh_from(k, p, self.ghost_src[k] as usize, &self.ghost_shift[k]);
        }
    }

    /// Interaction reach of the pair list: `(S + σ)·h_ij`, in units of h.
    pub fn reach_factor(&self) -> f64 {
        K::SUPPORT + self.config.skin
    }

    /// Rebuilds the own pair list (re-sorting particles by cell) and the periodic images.
    /// Periodic images are made only when `self_images` is set (the single-cell driver); in
    /// the runtime they arrive as halo particles from the neighbour cells.
    pub fn rebuild(&mut self, p: &mut Particles<D>) -> Result<(), PhysicsError> {
        self.split = None;
        self.sort_and_pair(p)?;
        if self.self_images && self.domain.any_periodic() {
            self.make_images(p)?;
        } else {
            self.clear_images();
        }
        self.finish_build(p);
        Ok(())
    }

    /// The first half of a rebuild split around an exchange (a runtime's migration): sorts
    /// the particles present now by cell and pairs them, while the particles that join
    /// arrive. [`Self::rebuild_finish`] pairs those, appended to the store after it, with
    /// everyone. The two halves give the pair list a whole [`Self::rebuild`] gives on the
    /// same store order: every pair within reach once, sorted by `(i, j)`; only the order of
    /// the store differs (the joiners stay at its end, unsorted, until the next rebuild).
    /// With periodic images of its own (`self_images`) the stepper does all the work in
    /// the second half.
    pub fn rebuild_start(&mut self, p: &mut Particles<D>) -> Result<(), PhysicsError> {
        self.split = None;
        if p.is_empty() || (self.self_images && self.domain.any_periodic()) {
            return Ok(());
        }
        self.sort_and_pair(p)?;
        self.split = Some(p.len());
        Ok(())
    }

    /// The second half of a split rebuild ([`Self::rebuild_start`]): the particles from
    /// `n_old` on joined the store since. Their pairs with every particle are searched on a
    /// cell list of the whole store and merged into the list. Without a first half (or when
    /// it had no particles) this is a whole [`Self::rebuild`].
    pub fn rebuild_finish(&mut self, p: &mut Particles<D>, n_old: usize) -> Result<(), PhysicsError> {
        match self.split.take() {
            Some(n) if n == n_old && p.len() >= n => {}
            _ => return self.rebuild(p),
        }
        let n = p.len();
        if n > n_old {
            let neighbour_err = neighbour_error(self.stats.steps);
            let reach_factor = self.reach_factor();
            // the cell list of the whole store: own–halo pairs are searched on it next
            let cell_size = self.cells.cell_size();
            self.cells.build(&p.x, cell_size).map_err(neighbour_err)?;
            let mut found = Vec::new();
            self.cells
                .cross_pairs(&p.x, &p.h, &p.x[n_old..], &p.h[n_old..], reach_factor, 0.0, &mut found)
                .map_err(neighbour_err)?;
            // [i, k] sorted by (i, k): a joiner's index is n_old + k; a pair of two joiners is
            // found from both ends (and each with itself): keep it once, as (smaller, larger)
            let joined = found.into_iter().filter_map(|[i, k]| {
                let j = n_old as u32 + k;
                (i < j).then_some([i, j])
            });
            let old = std::mem::take(&mut self.pairs);
            self.pairs = merge_sorted(old, joined);
        }
        self.clear_images();
        self.finish_build(p);
        Ok(())
    }

    /// Sorts the particles by cell (with their half-step values) and builds the own pair list.
    fn sort_and_pair(&mut self, p: &mut Particles<D>) -> Result<(), PhysicsError> {
        let step = self.stats.steps;
        let reach_factor = self.reach_factor();
        let cell_size = reach_factor * cell_h(&p.h);
        let neighbour_err = neighbour_error(step);
        if !p.is_empty() {
            // sort the particles by cell for locality, then build on the sorted positions
            self.cells.build(&p.x, cell_size).map_err(neighbour_err)?;
            let perm = self.cells.cell_order();
            p.permute(&perm);
            if self.v_half.len() == perm.len() {
                let v: Vec<_> = perm.iter().map(|&k| self.v_half[k as usize]).collect();
                let r: Vec<_> = perm.iter().map(|&k| self.rho_half[k as usize]).collect();
                let e: Vec<_> = perm.iter().map(|&k| self.e_half[k as usize]).collect();
                (self.v_half, self.rho_half, self.e_half) = (v, r, e);
            }
            if self.s_half.len() == perm.len() {
                self.s_half = perm.iter().map(|&k| self.s_half[k as usize]).collect();
            }
            self.cells.build(&p.x, cell_size).map_err(neighbour_err)?;
        }
        self.cells
            .pairs(&p.x, &p.h, reach_factor, 0.0, &mut self.pairs)
            .map_err(neighbour_err)
    }

    fn clear_images(&mut self) {
        self.ghosts.clear();
        self.ghost_src.clear();
        self.ghost_shift.clear();
        self.ghost_pairs.clear();
    }

    /// The periodic images of the own particles within reach of a periodic face, and their
    /// pairs with the own particles.
    fn make_images(&mut self, p: &Particles<D>) -> Result<(), PhysicsError> {
        self.clear_images();
        let step = self.stats.steps;
        let reach_factor = self.reach_factor();
        let h_max = p.h.iter().cloned().fold(0.0, f64::max);
        for i in 0..p.len() {
            let (src, shifts) = (&mut self.ghost_src, &mut self.ghost_shift);
            self.domain.for_each_image(&p.x[i], reach_factor * h_max, |s| {
                src.push(i as u32);
                shifts.push(s);
            });
        }
        for k in 0..self.ghost_src.len() {
            self.ghosts
                .push_from(p, self.ghost_src[k] as usize, &self.ghost_shift[k]);
        }
        self.cells
            .cross_pairs(
                &p.x,
                &p.h,
                &self.ghosts.x,
                &self.ghosts.h,
                reach_factor,
                0.0,
                &mut self.ghost_pairs,
            )
            .map_err(neighbour_error(step))
    }

    /// The skin test's reference state and the counters of a finished build.
    fn finish_build(&mut self, p: &Particles<D>) {
        self.x_build.clone_from(&p.x);
        self.h_build.clone_from(&p.h);
        self.frame_v = self.next_frame(p);
        self.frame_next = None;
        self.frame_u = Vector::zeros();
        self.need_rebuild = false;
        self.stats.rebuilds += 1;
        self.stats.pairs = self.pairs.len();
        self.stats.halo_pairs = self.ghost_pairs.len();
    }

    /// Own–halo pairs `(own i, halo k)` within the list reach, for a halo whose membership is
    /// fixed until the next rebuild. Valid right after [`Self::rebuild`] (it uses the cell
    /// list built there, on the current positions).
    pub fn halo_pairs(&self, p: &Particles<D>, halo: &Halo<D>, out: &mut Vec<[u32; 2]>) -> Result<(), PhysicsError> {
        self.cells
            .cross_pairs(&p.x, &p.h, &halo.x, &halo.h, self.reach_factor(), 0.0, out)
            .map_err(neighbour_error(self.stats.steps))
    }

    /// Phase 4 of the single-cell driver: all rates (own pairs, periodic images, walls).
    pub fn compute_rates(&mut self, p: &mut Particles<D>) {
        if self.needs_prepass() {
            self.gradients_local(p);
        }
        self.forces_local(p);
        self.finish_forces(p);
    }

    /// Whether a step has a pre-pass before the force pass (and a runtime a gradient halo
    /// exchange): second-order or corrected schemes, and the hourglass control (its
    /// deformation gradients sum over own and halo pairs).
    pub fn needs_prepass(&self) -> bool {
        S::NEEDS_GRADIENTS || self.mats.needs_deformation_gradient()
    }

    /// Pre-pass (gradients for second order, kernel-correction matrices for corrected
    /// schemes, deformation gradients of the hourglass control) over own pairs and periodic
    /// images. No-op when nothing needs it.
    pub fn gradients_local(&mut self, p: &mut Particles<D>) {
        if !self.needs_prepass() {
            return;
        }
        self.prepass = Prepass::Open;
        if S::NEEDS_GRADIENTS {
            scheme::clear_prepass(p, S::RECONSTRUCTS, S::CORRECTED);
            scheme::prepass_own(&self.kernel, p, &self.pairs, S::RECONSTRUCTS, S::CORRECTED);
            scheme::prepass_halo(
                &self.kernel,
                p,
                &self.ghosts,
                &self.ghost_pairs,
                S::RECONSTRUCTS,
                S::CORRECTED,
            );
        }
        if self.mats.needs_deformation_gradient() {
            scheme::solid::hourglass_prepass_own(&self.kernel, &self.mats, p, &self.pairs);
            scheme::solid::hourglass_prepass_halo(&self.kernel, &self.mats, p, &self.ghosts, &self.ghost_pairs);
        }
    }

    /// Adds the pre-pass contributions of an external halo (a neighbour cell's particles).
    pub fn gradients_external(&self, p: &mut Particles<D>, halo: &Halo<D>, pairs: &[[u32; 2]]) {
        if S::NEEDS_GRADIENTS {
            scheme::prepass_halo(&self.kernel, p, halo, pairs, S::RECONSTRUCTS, S::CORRECTED);
        }
        if self.mats.needs_deformation_gradient() {
            scheme::solid::hourglass_prepass_halo(&self.kernel, &self.mats, p, halo, pairs);
        }
    }

    /// Call once all pre-pass contributions (local and external) are in, and **before**
    /// sending gradients to neighbours: inverts the correction matrices, corrects the
    /// gradients, forms the deformation gradients and copies them to the periodic images.
    /// Idempotent within a step.
    pub fn finish_gradients(&mut self, p: &mut Particles<D>) {
        // open only after gradients_local of a step that needs a pre-pass
        if self.prepass != Prepass::Open {
            return;
        }
        if S::NEEDS_GRADIENTS {
            scheme::finish_prepass(p);
        }
        if self.mats.needs_deformation_gradient() {
            scheme::solid::hourglass_finish(p);
        }
        if self.mats.stretch_h_cap > 1.0 {
            scheme::solid::stretch_update(p, self.mats.stretch_h_cap);
        }
        for k in 0..self.ghosts.len() {
            self.ghosts.refresh_gradients_from(k, p, self.ghost_src[k] as usize);
        }
        self.prepass = Prepass::Done;
    }

    /// Force pass over own pairs, periodic images and walls (clears the rates first). When
    /// the step has a pre-pass ([`Self::needs_prepass`]), [`Self::gradients_local`] (and the
    /// external contributions) must have run in this step: this finishes the pre-pass if it
    /// is still open, and refuses (debug builds) gradients left over from an earlier step.
    pub fn forces_local(&mut self, p: &mut Particles<D>) {
        debug_assert!(
            !self.needs_prepass() || self.prepass != Prepass::Stale,
            "forces_local without gradients_local in this step: the pre-pass fields are stale"
        );
        self.finish_gradients(p);
        // consumed: the next force pass needs a new pre-pass
        self.prepass = Prepass::Stale;
        p.zero_rates();
        if self.mats.kernel_sums {
            let kernel = &self.kernel;
            let w_self = p.h.iter().map(|&h| kernel.w::<D>(0.0, h));
            let vol = p.m.iter().zip(&p.rho).map(|(m, r)| m / r);
            let uncalibrated = p
                .density_scale
                .as_ref()
                .is_none_or(|k| k.len() != p.x.len() || k.iter().any(|k| k.is_nan()));
            p.kernel_sums
                .get_or_insert_with(Default::default)
                .clear(w_self, vol, uncalibrated);
        }
        let own = scheme::forces_own(&self.kernel, &self.scheme, &self.mats, p, &self.pairs);
        let images = scheme::forces_halo(
            &self.kernel,
            &self.scheme,
            &self.mats,
            p,
            &self.ghosts,
            &self.ghost_pairs,
        );
        self.profile.interactions += (own + images) as u64;
        self.profile.listed += (self.pairs.len() + self.ghost_pairs.len()) as u64;
        for w in &self.walls {
            w.apply(&p.x, &mut p.dvdt);
        }
    }

    /// Adds the force contributions of an external halo.
    pub fn forces_external(&self, p: &mut Particles<D>, halo: &Halo<D>, pairs: &[[u32; 2]]) {
        scheme::forces_halo(&self.kernel, &self.scheme, &self.mats, p, halo, pairs);
    }

    /// Call once every force contribution (own pairs, images, external halos) is in, before
    /// the kick: a particle without a kernel-sum calibration (the first force pass, or one
    /// restored from a checkpoint that had none) takes it from its current state
    /// ([`crate::density::calibration`]). No-op for the continuity update.
    pub fn finish_forces(&mut self, p: &mut Particles<D>) {
        if !self.mats.kernel_sums || p.kernel_sums.is_none() {
            return;
        }
        let mut kappa = std::mem::take(p.density_scale_column());
        if let Some(sums) = p.kernel_sums.as_ref() {
            for (i, k) in kappa.iter_mut().enumerate().filter(|(_, k)| k.is_nan()) {
                // solids (a strength or damage law) keep the continuity equation
                // ([`crate::density`], "Who follows it")
                let solid = self
                    .solids
                    .get(p.material[i] as usize)
                    .is_some_and(|m| m.as_ref().is_some_and(|m| m.is_solid()));
                let (vol, w_self) = (p.m[i] / p.rho[i], self.kernel.w::<D>(0.0, p.h[i]));
                let (number, shepard) = sums.of(i, w_self, vol);
                let spread = sums.volume_spread(i, w_self, vol);
                *k = if solid {
                    0.0
                } else {
                    crate::density::calibration(number, shepard, spread, p.m[i], p.rho[i])
                };
            }
        }
        p.density_scale = Some(kappa);
    }

    /// The end-of-step density of the kernel-sum update: a particle that follows the sum
    /// takes its calibrated number density ([`crate::density::anchored`]), the others keep
    /// the kick's (continuity) density.
    fn anchor_density(&mut self, p: &mut Particles<D>) {
        if !self.mats.kernel_sums {
            return;
        }
        let (Some(sums), Some(kappa)) = (p.kernel_sums.as_ref(), p.density_scale.as_mut()) else {
            return;
        };
        if sums.len() != p.rho.len() || kappa.len() != p.rho.len() {
            return;
        }
        for (i, k) in kappa.iter_mut().enumerate() {
            if *k > 0.0 {
                // in tension a kernel-sum density clumps (the tensile instability of summation
                // SPH): below −10⁻³ ρc², so a body at rest near p = 0 does not switch on
                // round-off, the particle keeps the continuity equation for good
                if p.p[i] < -crate::density::TENSION_FRACTION * p.rho[i] * p.c[i] * p.c[i] {
                    *k = 0.0;
                    continue;
                }
                let (number, _) = sums.of(i, self.kernel.w::<D>(0.0, p.h[i]), p.m[i] / p.rho[i]);
                p.rho[i] = crate::density::anchored(number, *k, p.m[i], p.rho[i]);
            }
        }
    }

    /// Largest stable step and the index of the particle that limits it.
    pub fn max_dt(&self, p: &Particles<D>) -> (f64, usize) {
        let cfl = self.config.cfl;
        let mut best = (f64::INFINITY, 0);
        // the anisotropic kernel's shortest axis is at least the density-sized h
        let aniso = self.mats.stretch_anisotropic;
        for i in 0..p.len() {
            let h = if aniso { p.h[i] / stretch_of(p, i) } else { p.h[i] };
            let speed = p.vsig[i].max(p.c[i]);
            let mut dt = if speed > 0.0 { h / speed } else { f64::INFINITY };
            let a = p.dvdt[i].norm();
            if a > 0.0 {
                dt = dt.min((h / a).sqrt());
            }
            // relative change of density (and of energy when it falls, for an EOS whose e must
            // stay positive) per step bounded by the Courant number: a predicted ρ or e cannot
            // change sign within one step
            let drho = p.drhodt[i].abs();
            if drho > 0.0 {
                dt = dt.min(p.rho[i] / drho);
            }
            if p.dedt[i] < 0.0 && p.e[i] > 0.0 && self.eos[p.material[i] as usize].energy_must_stay_positive() {
                dt = dt.min(p.e[i] / -p.dedt[i]);
            }
            for w in &self.walls {
                dt = dt.min(w.max_dt(&p.x[i], &p.v[i], p.e[i]));
            }
            let dt = cfl * dt;
            if dt < best.0 {
                best = (dt, i);
            }
        }
        best
    }

    /// The half-step values `(v½, ρ½, e½)` of the current step, one per own particle (empty
    /// before the first [`Self::kick_drift`]). The runtime carries them with particles that
    /// migrate between cells mid-step.
    pub fn half_step(&self) -> (&[Vector<D>], &[f64], &[f64]) {
        (&self.v_half, &self.rho_half, &self.e_half)
    }

    /// Takes the half-step values out (to extend them as particles join; give them back with
    /// [`Self::set_half_step`]).
    pub fn take_half_step(&mut self) -> (Vec<Vector<D>>, Vec<f64>, Vec<f64>) {
        (
            std::mem::take(&mut self.v_half),
            std::mem::take(&mut self.rho_half),
            std::mem::take(&mut self.e_half),
        )
    }

    /// Replaces the half-step values after particles were added or removed mid-step (e.g. by
    /// migration); each vector must have one entry per own particle, in store order, for
    /// [`Self::kick`] and [`Self::rebuild`] to use them.
    pub fn set_half_step(&mut self, v: Vec<Vector<D>>, rho: Vec<f64>, e: Vec<f64>) {
        self.v_half = v;
        self.rho_half = rho;
        self.e_half = e;
    }

    /// The skin test one step ahead: whether a step of any size up to `dt` (from the current
    /// state and rates, as [`Self::kick_drift`] would take it) could invalidate the pair list.
    /// It bounds the displacement by `d_i + dt |v_i − v_f| + dt²/2 |a_i|` (`v_f` the
    /// reference velocity of a [`SkinFrame`], zero in the lab frame) and the smoothing length
    /// by the larger of its current value and the one predicted from `ρ_i + dt dρ_i/dt`, then
    /// applies the criterion of [`Self::needs_rebuild`]. A runtime that decides rebuilds
    /// collectively at the end of a step (for the next one) uses this instead of the test
    /// after the drift. Returns the frames in which the test fails for some own particle: the
    /// runtime ors its cells' masks and rebuilds when every frame fails somewhere
    /// ([`FRAMES_ALL`]).
    pub fn rebuild_frames_within(&self, p: &Particles<D>, dt: f64) -> u8 {
        if self.need_rebuild || self.x_build.len() != p.len() {
            return FRAMES_ALL;
        }
        self.failing_frames(p, dt, false)
    }

    /// [`Self::rebuild_frames_within`] for a list about to be rebuilt from the current
    /// positions and smoothing lengths (a pipelined runtime votes on a rebuild step before
    /// its rebuild): only the next step's displacement and growth count.
    pub fn rebuild_frames_within_fresh(&self, p: &Particles<D>, dt: f64) -> u8 {
        self.failing_frames(p, dt, true)
    }

    /// Sets the reference velocity of the skin test from the next build on
    /// ([`SkinFrame::Moving`]; ignored in the lab frame). A runtime gives every cell the same one.
    pub fn set_frame_velocity(&mut self, v: Vector<D>) {
        self.frame_next = Some(v);
    }

    /// The reference velocity a build now would take.
    fn next_frame(&self, p: &Particles<D>) -> Vector<D> {
        match self.config.skin_frame {
            SkinFrame::Lab => Vector::zeros(),
            SkinFrame::Moving => match self.frame_next {
                Some(v) => v,
                None if self.frame_from_particles => {
                    let (lo, hi) = velocity_range(&p.v);
                    mid_range(&lo, &hi)
                }
                None => self.frame_v,
            },
        }
    }

    /// [`Self::rebuild_frames_within`] one step later: the frames in which that test, taken
    /// after a further step of `dt` (each particle moved on with its current velocity and
    /// acceleration), would fail; `fresh`: for a list built from the current state. A
    /// pipelined runtime rebuilds at the end of the next step where this fails everywhere
    /// and the one-step test holds (late rebuild): it predicts the one-step test the runtime
    /// would otherwise take at the next step's drift. A list built at a step's end must also
    /// cover the next drift, so lists that live a few steps rebuild more often this way
    /// (BENCHMARKS, session 16); a miss is caught by the test after the drift as before.
    pub fn rebuild_frames_two_ahead(&self, p: &Particles<D>, dt: f64, fresh: bool) -> u8 {
        if !fresh && (self.need_rebuild || self.x_build.len() != p.len()) {
            return FRAMES_ALL;
        }
        self.frames_failing(p, dt, fresh, true)
    }

    /// The frames in which some own particle fails the skin test after a further step of up
    /// to `dt` (0: now), from the build (`fresh`: from a build at the current state).
    fn failing_frames(&self, p: &Particles<D>, dt: f64, fresh: bool) -> u8 {
        self.frames_failing(p, dt, fresh, false)
    }

    /// [`Self::failing_frames`]; `two_ahead`: the same test after a first step of `dt` along
    /// each particle's current velocity and acceleration.
    fn frames_failing(&self, p: &Particles<D>, dt: f64, fresh: bool, two_ahead: bool) -> u8 {
        let half_support = 0.5 * K::SUPPORT;
        let half_skin = 0.5 * self.config.skin;
        let eta = self.config.eta;
        let dt = if dt.is_finite() { dt.max(0.0) } else { 0.0 };
        // the moving frame's reference motion so far and its velocity over the next step
        let (u, vf) = if fresh {
            (Vector::<D>::zeros(), self.next_frame(p))
        } else {
            (self.frame_u, self.frame_v)
        };
        let mut failed = match self.config.skin_frame {
            SkinFrame::Lab => FRAME_MOVING,
            SkinFrame::Moving => 0,
        };
        for i in 0..p.len() {
            if failed == FRAMES_ALL {
                break;
            }
            let (x0, h0) = if fresh {
                (p.x[i], p.h[i])
            } else {
                (self.x_build[i], self.h_build[i])
            };
            let grown = if dt > 0.0 {
                let ahead = if two_ahead { 2.0 * dt } else { dt };
                (p.h[i].max(predicted_h::<D>(p, i, ahead, eta)) - h0).max(0.0)
            } else {
                (p.h[i] - h0).max(0.0)
            };
            let a = p.dvdt[i];
            let ahead = 0.5 * dt * dt * a.norm();
            let budget = half_skin * h0 - half_support * grown;
            // two ahead: the displacement and velocity after the first step, the frame moved on
            let (first, v) = if two_ahead {
                (dt * p.v[i] + 0.5 * dt * dt * a, p.v[i] + dt * a)
            } else {
                (Vector::<D>::zeros(), p.v[i])
            };
            let dx = p.x[i] - x0 + first;
            let u = if two_ahead { u + dt * vf } else { u };
            if failed & FRAME_LAB == 0 {
                let need = dx.norm() + dt * v.norm() + ahead;
                if need.is_nan() || need > budget {
                    failed |= FRAME_LAB;
                }
            }
            if failed & FRAME_MOVING == 0 {
                let need = (dx - u).norm() + dt * (v - vf).norm() + ahead;
                if need.is_nan() || need > budget {
                    failed |= FRAME_MOVING;
                }
            }
        }
        failed
    }

    /// The largest smoothing length of `p` now or after a further step of up to `dt`, each
    /// particle's predicted from `ρ_i + dt dρ_i/dt` (the rates of the last force pass), as
    /// the skin test bounds it (each at most doubled). A late rebuild reports it at the drift
    /// for a list it builds at the step's end.
    pub fn h_max_within(&self, p: &Particles<D>, dt: f64) -> f64 {
        let eta = self.config.eta;
        let dt = if dt.is_finite() { dt.max(0.0) } else { 0.0 };
        (0..p.len())
            .map(|i| {
                // capped at twice the current value: a bound that grows without limit
                // would link every cell (the cell's check at the step's end keeps it exact)
                if dt > 0.0 {
                    p.h[i].max(predicted_h::<D>(p, i, dt, eta).min(2.0 * p.h[i]))
                } else {
                    p.h[i]
                }
            })
            .fold(0.0, f64::max)
    }

    /// The half-step deviatoric stresses `S½` of the current step (solid scenes; empty
    /// otherwise), one per own particle, for particles that migrate mid-step.
    pub fn solid_half_step(&self) -> &[Matrix3<f64>] {
        &self.s_half
    }

    /// Takes the half-step stresses out (see [`Self::take_half_step`]).
    pub fn take_solid_half_step(&mut self) -> Vec<Matrix3<f64>> {
        std::mem::take(&mut self.s_half)
    }

    /// Replaces the half-step stresses after particles were added or removed mid-step.
    pub fn set_solid_half_step(&mut self, s: Vec<Matrix3<f64>>) {
        self.s_half = s;
    }

    /// The own–own pair list (for tests and diagnostics).
    pub fn pairs(&self) -> &[[u32; 2]] {
        &self.pairs
    }
}

/// The error of a neighbour search at `step`.
fn neighbour_error(step: u64) -> impl Fn(crate::neighbour::NeighbourError) -> PhysicsError + Copy {
    move |e| PhysicsError::Neighbour {
        step,
        what: e.to_string(),
    }
}

/// The union of two pair lists each sorted by `(i, j)` (and disjoint), sorted by `(i, j)`.
fn merge_sorted(a: Vec<[u32; 2]>, b: impl Iterator<Item = [u32; 2]>) -> Vec<[u32; 2]> {
    let mut b = b.peekable();
    let mut out = Vec::with_capacity(a.len() + b.size_hint().0);
    for x in a {
        while let Some(&y) = b.peek() {
            if y < x {
                out.push(y);
                b.next();
            } else {
                break;
            }
        }
        out.push(x);
    }
    out.extend(b);
    out
}

/// Particle `i`'s stretch factor of the smoothing length (1 without the option).
#[inline]
fn stretch_of<const D: usize>(p: &Particles<D>, i: usize) -> f64 {
    p.solid.as_ref().map_or(1.0, |sf| sf.stretch_of(i))
}

/// Particle `i`'s smoothing length `η (m/ρ)^{1/D}` (times its stretch factor) from its density predicted `dt` ahead
/// (∞ when that density is not positive).
fn predicted_h<const D: usize>(p: &Particles<D>, i: usize, dt: f64, eta: f64) -> f64 {
    let rho_pred = p.rho[i] + dt * p.drhodt[i];
    if rho_pred > 0.0 {
        eta * stretch_of(p, i) * crate::kernel::particle_size::<D>(p.m[i] / rho_pred)
    } else {
        f64::INFINITY
    }
}
