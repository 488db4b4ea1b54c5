//! The typed scene schema: what a scene file may say, its defaults, and its semantic rules.
//!
//! Every table denies unknown keys. Defaults are filled in by the loader
//! ([`super::parse_scene`]): after loading, vectors have `dimension` components,
//! `domain.periodic` has one flag per axis and every wall has its `position`. The file `inputs/reference.toml`
//! documents every key with comments.
//!
//! The references named by `[exact]`: Toro 2009 Table 4.1 for the Riemann problems; Kamm &
//! Timmes LA-UR-07-2849 for Sedov–Taylor; Noh, J. Comput. Phys. 72 (1987) 78; Gresho & Chan,
//! Int. J. Numer. Meth. Fluids 11 (1990) 621 for the vortex; Steinberg UCRL-MA-106439 for
//! tin's Hugoniot.

use serde::{Deserialize, Serialize};

use super::expr::{Compiled, Expr};
use super::packing::{Packed, Packing, PackingMethod, RadiusDistribution};

use super::error::{ErrorKind, SceneError, SourceMap};

/// A whole scene: the physics, the initial particles and what to write.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Scene {
    /// Free-text title.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub title: Option<String>,
    /// Number of space dimensions: 1, 2 or 3.
    pub dimension: usize,
    /// Simulated end time, > 0.
    pub t_end: f64,
    /// Numerical method (all keys have defaults).
    #[serde(default)]
    pub method: Method,
    /// The simulation box.
    pub domain: Domain,
    /// Rigid walls (potential barriers); none by default.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub walls: Vec<Wall>,
    /// The base particle lattice.
    pub lattice: Lattice,
    /// Materials, referred to by name from regions.
    pub materials: Vec<Material>,
    /// Regions filled with particles, in order (earlier regions win overlaps); may be empty
    /// when `[[imports]]` bring the particles.
    #[serde(default)]
    pub regions: Vec<Region>,
    /// Random packings of discs or spheres, each body a region of its own material, placed
    /// before the regions (which fill around them); none by default.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub packings: Vec<Packing>,
    /// The bodies each packing generated (filled when the scene is checked).
    #[serde(skip)]
    pub packed: Vec<Packed>,
    /// Point energy sources added after the regions are filled.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub energy_injections: Vec<EnergyInjection>,
    /// What to write.
    #[serde(default)]
    pub output: Output,
    /// Probes recording time histories (VISAR-style velocity records); none by default.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub probes: Vec<Probe>,
    /// Section maps: a field binned on a plane, written with each snapshot and at the end;
    /// none by default.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub sections: Vec<Section>,
    /// Particles read from CSV files (an initial state from another code, or this code's own
    /// `final.csv`), added after the regions; none by default.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub imports: Vec<Import>,
    /// Ejecta planes: the matter beyond a plane against time; none by default.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub ejecta: Vec<Ejecta>,
    /// Reference solution for tests and benchmarks.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub exact: Option<Exact>,
    /// How the run is split into Voronoi cells (the parallel runtime); the CLI flags of
    /// `csph run` override each key. Without it (and without `--cells`) the single-cell
    /// driver runs.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub decomposition: Option<DecompositionSpec>,
    /// Where each key was written (filled by the loader; empty for a scene built in code).
    /// Used to put a line number on set-up errors.
    #[serde(skip)]
    pub source: SourceMap,
}

/// `[decomposition]`: the Voronoi decomposition of the parallel runtime. Every key is
/// optional; a CLI flag of the same name (`--cells`, `--threads`, `--decomposition` for
/// `mode`, `--sigma`, `--balance-every`, `--balance-trigger`, `--balance-gain`, `--balance-method`,
/// `--balance-load`, `--balance-weights`, `--balance-momentum`, `--placement`,
/// `--checkpoint-every`, `--trace-steps`, `--replace`, `--replace-by`) overrides it.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DecompositionSpec {
    /// Number of Voronoi cells (actors), ≥ 1; independent of the thread count.
    pub cells: Option<usize>,
    /// Worker threads, ≥ 1.
    pub threads: Option<usize>,
    /// `static` (fixed generators), `flow` (σ = 0, cells follow the matter) or `balance`.
    pub mode: Option<csph_runtime::Mode>,
    /// Weight σ of the balancing term, in [0, 1] (0 in flow mode, > 0 in balance mode).
    pub sigma: Option<f64>,
    /// Steps between load measurements and generator moves, ≥ 1.
    pub balance_every: Option<u64>,
    /// Compute max/mean over the open window (> 1, or 0: never) that closes a balancing
    /// window early, after at least half its steps.
    pub balance_trigger: Option<f64>,
    /// Balancing gain κ in (0, 1].
    pub balance_gain: Option<f64>,
    /// How the balancer moves generators: `extent` (the default) or `nearest` (the
    /// one-step method capped at a quarter of the nearest-generator distance).
    pub balance_method: Option<csph_runtime::BalanceMethod>,
    /// What the balancer counts as a cell's load: `compute` (the default) or `busy`
    /// (compute + exchange).
    pub balance_load: Option<csph_runtime::BalanceLoad>,
    /// Weights `[halo pair, particle]` against an own pair of the `pairs` load (>= 0).
    pub balance_weights: Option<[f64; 2]>,
    /// Second-order diffusion weight β of the `extent` method, in [1, 2) (1: first order).
    pub balance_momentum: Option<f64>,
    /// Steps a generator move may wait for the next rebuild the skin test asks for (0: at
    /// once, with a rebuild of its own).
    pub balance_defer: Option<u64>,
    /// Initial generators: `grid` (a lattice over the particles' bounding box), `domain` (a
    /// lattice over the whole domain box), `counts` (centroids of an equal-count recursive
    /// bisection of the particles), `crowded:F` with F in (0, 1] or `wave:A` with A in
    /// [0, 1).
    pub placement: Option<String>,
    /// Steps between checkpoints (0: none).
    pub checkpoint_every: Option<u64>,
    /// Steps recorded in trace.json.
    pub trace_steps: Option<u64>,
    /// Re-placing cells on ranks at balancing steps (several ranks, real or emulated): a
    /// fraction F in [0, 1) (move cells when the heaviest rank's compute would fall by at
    /// least F), `true` (the default F = 0.05) or `false` (cells keep their first rank).
    pub replace: Option<ReplaceSpec>,
    /// What re-placement weighs a cell by: `compute` (measured compute time, the default) or
    /// `particles` (its particle count: reproducible moves).
    pub replace_by: Option<csph_runtime::ReplaceWeight>,
    /// Fan-out of the tree that carries commands, reports and rebuild rounds between the
    /// coordinator and the cells (≥ 2, or 0: flat). Results do not depend on it.
    pub tree_fanout: Option<usize>,
    /// Margin (≥ 1, or 0: off) of a rebuild's halo-band hint over the last reported band:
    /// the link needs then travel with the geometry report (one round, not two). Results do
    /// not depend on it.
    pub band_hint: Option<f64>,
    /// Late rebuilds (with `method.pipelined_dt`): `off`, `moves` (generator moves' rebuilds
    /// at the end of a step, their links round hidden behind its force pass) or `all` (the
    /// skin test's too). Results agree to round-off either way.
    pub late_rebuild: Option<csph_runtime::LateRebuild>,
    /// How the cells order pair passes and halo exchanges: `inner_first` (own pairs while
    /// the halos travel), `blocking` (every halo awaited first) or `bulk_synchronous`
    /// (blocking, and a barrier of every cell after each exchange). Results are bitwise the
    /// same.
    pub exchange: Option<csph_runtime::ExchangeStrategy>,
}

/// The `decomposition.replace` key: a threshold or on/off.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(untagged)]
pub enum ReplaceSpec {
    /// `true`: the default threshold; `false`: never re-place.
    Switch(bool),
    /// The threshold fraction.
    Threshold(f64),
}

impl ReplaceSpec {
    /// The runtime's setting: `None` = never.
    pub fn threshold(self) -> Option<f64> {
        match self {
            ReplaceSpec::Switch(true) => csph_runtime::DecompositionConfig::default().replace,
            ReplaceSpec::Switch(false) => None,
            ReplaceSpec::Threshold(f) => Some(f),
        }
    }
}

/// Parses `--replace`: `off`, `on` or a fraction in [0, 1).
pub fn parse_replace(s: &str) -> Result<Option<f64>, String> {
    match s {
        "off" | "false" => Ok(None),
        "on" | "true" => Ok(ReplaceSpec::Switch(true).threshold()),
        _ => match s.parse::<f64>() {
            Ok(f) if (0.0..1.0).contains(&f) => Ok(Some(f)),
            _ => Err(format!("'{s}': expected off, on or a fraction in [0, 1)")),
        },
    }
}

/// Parses a placement (`grid`, `domain`, `counts`, `crowded:F`, `wave:A`); the error says what is
/// expected.
pub fn parse_placement(s: &str) -> Result<csph_runtime::Placement, String> {
    let expected =
        || format!("'{s}': expected grid, domain, counts, crowded:F with F in (0, 1] or wave:A with A in [0, 1)");
    match s {
        "grid" => return Ok(csph_runtime::Placement::Grid),
        "domain" => return Ok(csph_runtime::Placement::Domain),
        "counts" => return Ok(csph_runtime::Placement::Counts),
        _ => {}
    }
    if let Some(f) = s.strip_prefix("crowded:") {
        return match f.parse::<f64>() {
            Ok(fraction) if fraction > 0.0 && fraction <= 1.0 => Ok(csph_runtime::Placement::Crowded { fraction }),
            _ => Err(expected()),
        };
    }
    if let Some(a) = s.strip_prefix("wave:") {
        return match a.parse::<f64>() {
            Ok(amplitude) if (0.0..1.0).contains(&amplitude) => Ok(csph_runtime::Placement::Wave { amplitude }),
            _ => Err(expected()),
        };
    }
    Err(expected())
}

/// The SPH formulation.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum SchemeKind {
    /// Contact SPH: a 1D Riemann problem at every pair (Parshikov & Medin 2002).
    #[default]
    Csph,
    /// Classic SPH with Monaghan artificial viscosity.
    Sph,
}

/// Pair Riemann solver of the contact scheme.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum RiemannKind {
    /// Linearised (acoustic) contact solution, Parshikov & Medin 2002.
    #[default]
    Acoustic,
    /// HLLC approximate solver.
    Hllc,
}

/// Shape of the stretch-following kernel (`method.stretch_kernel`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum StretchKernel {
    /// A sphere of radius `h = η (m/ρ)^{1/D} · s`, s the largest isochoric stretch (capped).
    #[default]
    Spherical,
    /// An ellipsoid with semi-axis factors `min(cap, max(1, ν_k))` along the principal
    /// stretch directions: wider only where the body is stretched.
    Anisotropic,
}

/// `[method]`: the numerical method. Keys that only one scheme uses (`riemann`, `order`,
/// `limiter` for csph; `av_alpha`, `av_beta` for sph) are an error when written with the
/// other scheme; their defaults are always filled in here, and `used.toml` lists only the
/// keys of the scheme in use.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Method {
    /// Formulation; default `csph`.
    #[serde(default)]
    pub scheme: SchemeKind,
    /// Pair Riemann solver (csph only); default `acoustic`.
    #[serde(default)]
    pub riemann: RiemannKind,
    /// Reconstruction order 1 or 2 (csph only); default 2.
    #[serde(default = "default_order")]
    pub order: u8,
    /// Slope limiter (csph only); default `minmod`.
    #[serde(default)]
    pub limiter: Limiter,
    /// Kernel-gradient correction `G_ij = ½(L_i + L_j)∇W` (csph only); default true.
    #[serde(default = "yes")]
    pub correction: bool,
    /// Pair conduction in compression, coefficient α (csph only; Noh's artificial heat flux
    /// in pair form, `csph_physics::scheme::Csph::with_conduction`); default 1; >= 0, 0 off.
    #[serde(default = "default_conduction")]
    pub conduction: f64,
    /// Smoothing kernel; default cubic spline.
    #[serde(default)]
    pub kernel: KernelKind,
    /// `h = eta (m/rho)^(1/dim)`; default 1.2; > 0.
    #[serde(default = "default_eta")]
    pub eta: f64,
    /// Courant number in (0, 1]; default 0.3.
    #[serde(default = "default_cfl")]
    pub cfl: f64,
    /// Monaghan viscosity alpha (sph only); default 1.0; >= 0.
    #[serde(default = "one")]
    pub av_alpha: f64,
    /// Monaghan viscosity beta (sph only); default 2.0; >= 0.
    #[serde(default = "default_av_beta")]
    pub av_beta: f64,
    /// Neighbour-list skin as a fraction of h; default 0.4; >= 0.
    #[serde(default = "default_skin")]
    pub skin: f64,
    /// Monaghan's artificial stress coefficient ε for solids (0.3 in Gray, Monaghan & Swift
    /// 2001); default 0 (off); >= 0. The reference spacing is `lattice.spacing`.
    #[serde(default)]
    pub artificial_stress: f64,
    /// Stiffness hourglass control of bonded solid pairs, coefficient α (Ganzenmüller, CMAME
    /// 286 (2015) 87: a pair whose length differs from what its particles' deformation
    /// gradients predict from the initial positions gets a restoring force α E W δ/|X|²);
    /// default 0 (off); >= 0. Any cell count, no periodic axes. Meant for elastic bodies: the
    /// springs measure from the initial positions, so they also resist large plastic flow.
    #[serde(default)]
    pub hourglass_stiffness: f64,
    /// Cap of the stretch-following smoothing length of solids with strength; at least 1;
    /// default 1 (off). Each such particle's `h = η (m/ρ)^{1/D}` is multiplied by its
    /// largest isochoric principal stretch (from the deformation gradient fitted to its
    /// neighbours' initial positions), at most this cap, so that a kernel keeps its
    /// neighbours along a direction the body is stretched in (the hoop-stretched rim of a
    /// Taylor bar's foot otherwise cracks: BENCHMARKS, "Taylor bar"). Any cell count, no
    /// periodic axes.
    #[serde(default = "default_stretch_h_cap")]
    pub stretch_h_cap: f64,
    /// Shape of that kernel: `"spherical"` (default) or `"anisotropic"`, an ellipsoid that
    /// widens only along the stretched directions (by their isochoric stretch, up to the cap)
    /// and keeps the density-sized axis along the others, so the squeezed axis of a Taylor
    /// foot keeps its resolution. Needs `stretch_h_cap > 1`.
    #[serde(default)]
    pub stretch_kernel: StretchKernel,
    /// Take each step's size from the previous step's predicted state (after its drift, with
    /// the rates of the force pass before) instead of from its end state; default false.
    /// The decomposed runtime then overlaps the global time-step reduction with the force
    /// pass instead of holding every cell at a per-step barrier, and takes the rebuild
    /// decision from a look-ahead whose misses are caught after the drift and the step
    /// redone as a rebuild step. The single-cell driver follows the same rule, so results
    /// stay decomposition invariant.
    #[serde(default)]
    pub pipelined_dt: bool,
    /// The frame the skin test measures displacements in: "moving" (the list is kept while
    /// the test holds in the lab frame or relative to the mid-range velocity at the last
    /// rebuild, so a body in flight rebuilds on its internal motion only) or "lab"; default
    /// "moving".
    #[serde(default)]
    pub skin_frame: SkinFrame,
    /// How the density evolves: "kernel_sum" (default: a particle that starts in uniform
    /// matter of a fluid keeps a calibrated kernel number density, so shocked states follow
    /// the particle spacing; the others keep the continuity equation; see
    /// `csph_physics::density`) or "continuity" (the contact continuity equation alone,
    /// Parshikov & Medin's form).
    #[serde(default)]
    pub density: DensityUpdate,
}

/// Keys of `[method]` used by csph only.
const CSPH_ONLY: [&str; 5] = ["riemann", "order", "limiter", "correction", "conduction"];
/// Keys of `[method]` used by sph only.
const SPH_ONLY: [&str; 2] = ["av_alpha", "av_beta"];

fn default_order() -> u8 {
    2
}
fn default_av_beta() -> f64 {
    2.0
}
fn default_eta() -> f64 {
    1.2
}
fn default_conduction() -> f64 {
    // BENCHMARKS.md, "Shocked states": the conduction that spreads the entropy a shock
    // leaves where it forms
    1.0
}
fn default_cfl() -> f64 {
    0.3
}
fn default_stretch_h_cap() -> f64 {
    1.0
}

fn default_skin() -> f64 {
    // measured on 3D Sedov and 2D Gresho: 0.4 rebuilds half as often as 0.2 for 15-30 %
    // more listed pairs, 3-10 % faster overall (BENCHMARKS.md, physics core)
    0.4
}
fn one() -> f64 {
    1.0
}
fn yes() -> bool {
    true
}

impl Default for Method {
    fn default() -> Self {
        Method {
            scheme: SchemeKind::Csph,
            riemann: RiemannKind::Acoustic,
            order: default_order(),
            limiter: Limiter::Minmod,
            correction: true,
            conduction: default_conduction(),
            kernel: KernelKind::CubicSpline,
            eta: default_eta(),
            cfl: default_cfl(),
            av_alpha: one(),
            av_beta: default_av_beta(),
            skin: default_skin(),
            artificial_stress: 0.0,
            hourglass_stiffness: 0.0,
            stretch_h_cap: default_stretch_h_cap(),
            stretch_kernel: StretchKernel::Spherical,
            pipelined_dt: false,
            skin_frame: SkinFrame::Moving,
            density: DensityUpdate::KernelSum,
        }
    }
}

impl Method {
    /// The `[method]` keys the other scheme uses (left out of `used.toml`).
    pub fn unused_keys(&self) -> &'static [&'static str] {
        match self.scheme {
            SchemeKind::Csph => &SPH_ONLY,
            SchemeKind::Sph => &CSPH_ONLY,
        }
    }
}

/// `[domain]`: the simulation box.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Domain {
    /// Lower corner, `dimension` components.
    pub min: Vec<f64>,
    /// Upper corner, `dimension` components, each > the lower one.
    pub max: Vec<f64>,
    /// Periodic flag per axis (filled in with all `false`).
    #[serde(default)]
    pub periodic: Vec<bool>,
}

impl Domain {
    /// Length of the box along `axis`.
    #[inline]
    pub fn length(&self, axis: usize) -> f64 {
        self.max[axis] - self.min[axis]
    }
}

/// Which face of the box a wall closes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum WallSideSpec {
    /// The low face; matter lies at larger coordinates.
    Min,
    /// The high face; matter lies at smaller coordinates.
    Max,
}

/// `[[walls]]`: a rigid plane normal to an axis, acting as a potential barrier.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Wall {
    /// Normal axis, `0..dimension`, not periodic.
    pub axis: usize,
    /// Which side of the box the wall closes.
    pub side: WallSideSpec,
    /// Plane position (filled in with the domain's min or max on that axis).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub position: Option<f64>,
    /// Dimensionless multiplier of the barrier strength; default 1; > 0.
    #[serde(default = "one")]
    pub stiffness: f64,
    /// Barrier range in lattice spacings; default 1; > 0.
    #[serde(default = "one")]
    pub range: f64,
    /// A piston: the wall moves along its axis with this constant velocity (signed, along
    /// `+axis`; a `min` wall pushes into the matter with `velocity > 0`). At most one of
    /// `velocity`, `velocity_table`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub velocity: Option<f64>,
    /// A piston driven by a velocity history: rows `[t, u]` (times ≥ 0, strictly increasing),
    /// the velocity piecewise linear between them and constant before the first and after
    /// the last row.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub velocity_table: Option<Vec<[f64; 2]>>,
}

impl Wall {
    /// The wall's motion as the physics crate takes it (a constant velocity is a one-row table).
    pub fn motion(&self) -> csph_physics::boundary::WallMotion {
        use csph_physics::boundary::WallMotion;
        match (&self.velocity, &self.velocity_table) {
            (Some(u), _) => WallMotion::Table {
                t: vec![0.0],
                u: vec![*u],
            },
            (None, Some(rows)) => WallMotion::Table {
                t: rows.iter().map(|r| r[0]).collect(),
                u: rows.iter().map(|r| r[1]).collect(),
            },
            (None, None) => WallMotion::Fixed,
        }
    }

    /// The plane position: `position`, or the domain face on `side`.
    #[inline]
    pub fn plane(&self, domain: &Domain) -> f64 {
        self.position.unwrap_or(match self.side {
            WallSideSpec::Min => domain.min[self.axis],
            WallSideSpec::Max => domain.max[self.axis],
        })
    }
}

/// Lattice arrangement of the initial particles.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum LatticeKind {
    /// Square (2D) / cubic (3D) grid; evenly spaced in 1D.
    #[default]
    Cubic,
    /// Close-packed: in 2D rows of pitch √3/2 spacing, alternate rows shifted by half a
    /// spacing; in 3D such layers √(2/3) spacing apart in ABC (face-centred cubic) stacking.
    /// Nearest neighbours one spacing apart.
    Hexagonal,
    /// Concentric rings about the centre of each sphere region in 2D (discs and rings get a
    /// smooth, staircase-free surface), and about the axis of each cylinder region in 3D
    /// (layers of such discs: a smooth mantle and the exact mass); other shapes use the
    /// square (cubic) lattice.
    Polar,
}

/// `[lattice]`: the base particle lattice.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Lattice {
    /// Base particle spacing, > 0.
    pub spacing: f64,
    /// Arrangement; default cubic.
    #[serde(default)]
    pub kind: LatticeKind,
}

// ------------------------------------------------------------------------------------------
// Types the scene embeds directly from the physics crate (their serde forms are the scene
// syntax); `check_eos` below validates EosSpec's fields with line numbers.
// ------------------------------------------------------------------------------------------

pub use csph_physics::{density::DensityUpdate, eos::EosSpec, kernel::KernelKind, scheme::Limiter, stepper::SkinFrame};

/// Shape checks of an EOS table: a preset, or every parameter; explicit values next to a
/// preset adjust it. Preset names are checked when the EOS is built.
/// Validates a material's strength and damage laws against its EOS (the bulk modulus turns a
/// Poisson ratio into a shear modulus; ρ0 is the pair-density rule's default reference), so
/// that a bad parameter is reported with its file, line and key, naming the material.
fn check_decomposition(d: &DecompositionSpec, c: &Checks<'_>) -> Result<(), SceneError> {
    // TOML integers are 64-bit signed: larger ones could not be written to used.toml
    for (name, v) in [
        ("cells", d.cells.map(|v| v as u64)),
        ("threads", d.threads.map(|v| v as u64)),
        ("balance_every", d.balance_every),
        ("balance_defer", d.balance_defer),
        ("checkpoint_every", d.checkpoint_every),
        ("trace_steps", d.trace_steps),
        ("tree_fanout", d.tree_fanout.map(|v| v as u64)),
    ] {
        if let Some(v) = v
            && v > i64::MAX as u64
        {
            return Err(c.fail(
                &format!("decomposition.{name}"),
                format!("{v} is larger than the largest TOML integer, {}", i64::MAX),
            ));
        }
    }
    if d.cells == Some(0) {
        return Err(c.fail("decomposition.cells", "must be >= 1 (one cell is the whole domain)"));
    }
    if d.threads == Some(0) {
        return Err(c.fail("decomposition.threads", "must be >= 1"));
    }
    if let Some(t) = d.threads
        && t > csph_runtime::MAX_THREADS
    {
        return Err(c.fail(
            "decomposition.threads",
            format!(
                "{t} worker threads: more than the limit of {} (each is an OS thread)",
                csph_runtime::MAX_THREADS
            ),
        ));
    }
    if let Some(s) = d.sigma
        && !(0.0..=1.0).contains(&s)
    {
        return Err(c.fail("decomposition.sigma", format!("must be in [0, 1], got {s}")));
    }
    match (d.mode, d.sigma) {
        (Some(csph_runtime::Mode::Flow), Some(s)) if s != 0.0 => {
            return Err(c.fail(
                "decomposition.sigma",
                format!("flow mode means sigma = 0, got {s} (use mode = \"balance\" for sigma > 0)"),
            ));
        }
        (Some(csph_runtime::Mode::Balance), Some(0.0)) => {
            return Err(c.fail(
                "decomposition.sigma",
                "balance mode needs sigma > 0 (sigma = 0 is flow)",
            ));
        }
        _ => {}
    }
    if d.balance_every == Some(0) {
        return Err(c.fail("decomposition.balance_every", "must be >= 1"));
    }
    if let Some(t) = d.balance_trigger
        && !(t == 0.0 || (t > 1.0 && t.is_finite()))
    {
        return Err(c.fail(
            "decomposition.balance_trigger",
            format!("must be 0 (never) or a compute max/mean above 1, got {t}"),
        ));
    }
    if let Some(k) = d.balance_gain
        && !(k > 0.0 && k <= 1.0)
    {
        return Err(c.fail("decomposition.balance_gain", format!("must be in (0, 1], got {k}")));
    }
    if let Some(b) = d.balance_momentum
        && !(1.0..2.0).contains(&b)
    {
        return Err(c.fail(
            "decomposition.balance_momentum",
            format!("must be in [1, 2) (1 = first-order diffusion), got {b}"),
        ));
    }
    if let Some(w) = d.balance_weights
        && w.iter().any(|x| !(x.is_finite() && *x >= 0.0))
    {
        return Err(c.fail(
            "decomposition.balance_weights",
            format!("the weights of a halo pair and a particle must be finite and >= 0, got {w:?}"),
        ));
    }
    if let Some(p) = &d.placement {
        parse_placement(p).map_err(|e| c.fail("decomposition.placement", e))?;
    }
    if d.tree_fanout == Some(1) {
        return Err(c.fail("decomposition.tree_fanout", "must be >= 2 (or 0: flat), got 1"));
    }
    if let Some(m) = d.band_hint
        && !(m == 0.0 || (m >= 1.0 && m.is_finite()))
    {
        return Err(c.fail(
            "decomposition.band_hint",
            format!("must be 0 (no hint) or a margin >= 1, got {m}"),
        ));
    }
    if let Some(ReplaceSpec::Threshold(f)) = d.replace
        && !(0.0..1.0).contains(&f)
    {
        return Err(c.fail(
            "decomposition.replace",
            format!("must be true, false or a fraction in [0, 1), got {f}"),
        ));
    }
    Ok(())
}

/// Region spacings below this times the domain's coordinates are refused: sites one spacing
/// apart would round to the same position.
const MIN_RELATIVE_SPACING: f64 = 1e-9;

/// Checks a region's shape (its parts, for a composite) and compiles its conditions.
fn check_shape(shape: &mut Shape, shape_key: &str, dim: usize, c: &Checks<'_>) -> Result<(), SceneError> {
    let corners = |min: &[f64], max: &[f64], c: &Checks<'_>| -> Result<(), SceneError> {
        c.vector(&format!("{shape_key}.min"), min, dim)?;
        c.vector(&format!("{shape_key}.max"), max, dim)?;
        if let Some(a) = (0..dim).find(|&a| min[a] >= max[a]) {
            return Err(c.fail(
                &format!("{shape_key}.max"),
                format!("max[{a}] = {} must exceed min[{a}] = {}", max[a], min[a]),
            ));
        }
        Ok(())
    };
    match shape {
        Shape::Box { min, max } => corners(min, max, c)?,
        Shape::Sphere {
            center,
            radius,
            inner_radius,
        } => {
            c.vector(&format!("{shape_key}.center"), center, dim)?;
            c.positive(&format!("{shape_key}.radius"), *radius)?;
            if let Some(ri) = inner_radius
                && !(ri.is_finite() && *ri >= 0.0 && ri < radius)
            {
                return Err(c.fail(
                    &format!("{shape_key}.inner_radius"),
                    format!("must lie in [0, radius = {radius}), got {ri}"),
                ));
            }
        }
        Shape::Cylinder {
            base,
            axis,
            length,
            radius,
        } => {
            c.vector(&format!("{shape_key}.base"), base, dim)?;
            if *axis >= dim {
                return Err(c.fail(
                    &format!("{shape_key}.axis"),
                    format!("must be < dimension = {dim}, got {axis}"),
                ));
            }
            c.positive(&format!("{shape_key}.length"), *length)?;
            c.positive(&format!("{shape_key}.radius"), *radius)?;
        }
        Shape::Expression { inside, min, max } => {
            corners(min, max, c)?;
            let mut mid = [0.0; 3];
            for a in 0..dim {
                mid[a] = 0.5 * (min[a] + max[a]);
            }
            inside.compile(&format!("{shape_key}.inside"), &mid, |e, x| e.holds(x).map(|_| ()), c)?;
        }
        Shape::Union { of } | Shape::Intersection { of } => check_parts(of, 1, shape_key, dim, c)?,
        Shape::Difference { of } => check_parts(of, 2, shape_key, dim, c)?,
    }
    Ok(())
}

/// The parts of a composite shape: at least `need`, each checked.
fn check_parts(of: &mut [Shape], need: usize, shape_key: &str, dim: usize, c: &Checks<'_>) -> Result<(), SceneError> {
    if of.len() < need {
        return Err(c.fail(
            &format!("{shape_key}.of"),
            format!("needs at least {need} shape(s), got {}", of.len()),
        ));
    }
    for (k, part) in of.iter_mut().enumerate() {
        check_shape(part, &format!("{shape_key}.of[{k}]"), dim, c)?;
    }
    Ok(())
}

/// A shape must be at least one particle spacing across on every axis (in every dimension
/// alike: a box, a ball and a cylinder narrower than the spacing would get one particle, or
/// none, depending on the lattice).
fn check_shape_resolution(
    shape: &Shape,
    shape_key: &str,
    spacing: f64,
    dim: usize,
    c: &Checks<'_>,
) -> Result<(), SceneError> {
    // the extents, each with the key that sets it
    let mut extents: Vec<(f64, String)> = Vec::new();
    match shape {
        Shape::Box { min, max } => {
            for a in 0..dim {
                extents.push((max[a] - min[a], format!("{shape_key}.max")));
            }
        }
        Shape::Sphere { radius, .. } => extents.push((2.0 * radius, format!("{shape_key}.radius"))),
        Shape::Cylinder { length, radius, .. } => {
            extents.push((*length, format!("{shape_key}.length")));
            if dim > 1 {
                extents.push((2.0 * radius, format!("{shape_key}.radius")));
            }
        }
        // a composite's parts are checked on their own; its box must hold a site
        Shape::Expression { .. } | Shape::Union { .. } | Shape::Difference { .. } | Shape::Intersection { .. } => {
            for a in 0..dim {
                let (lo, hi) = shape.bounds(a);
                extents.push((hi - lo, shape_key.to_string()));
            }
        }
    }
    for (extent, key) in extents {
        // a little slack: a shape exactly one spacing across is fine
        if extent < spacing * (1.0 - 1e-9) {
            return Err(c.fail(
                &key,
                format!(
                    "the shape is {extent:e} across, less than the particle spacing {spacing:e}: it \
                     cannot be resolved (make it larger or the spacing smaller)"
                ),
            ));
        }
    }
    Ok(())
}

fn check_solid_models(m: &Material, mat_key: &str, c: &Checks<'_>) -> Result<(), SceneError> {
    use csph_physics::strength::SolidModelError as E;
    let eos = m.eos.resolve().ok();
    let fail = |what: &str, err: E| {
        let sub = match &err {
            E::InvalidParameter { key, .. } | E::MissingParameter { key, .. } | E::Conflict { key, .. } => {
                format!("{mat_key}.{what}.{key}")
            }
            E::NeedsBulkModulus { .. } => format!("{mat_key}.{what}.poisson_ratio"),
            E::UnknownPreset { .. } => format!("{mat_key}.{what}.preset"),
        };
        c.fail(&sub, format!("material '{}': {what}: {err}", m.name))
    };
    if matches!(
        m.strength,
        Some(csph_physics::strength::StrengthSpec::JohnsonHolmquist2 { .. })
    ) && matches!(m.damage, Some(csph_physics::damage::DamageSpec::PairDensity { .. }))
    {
        return Err(c.fail(
            &format!("{mat_key}.damage.kind"),
            format!(
                "material '{}': the johnson_holmquist2 strength law carries its own damage; the \
                 pair_density rule writes the damage field too, so the two cannot be combined",
                m.name
            ),
        ));
    }
    if let Some(st) = &m.strength {
        if matches!(st, csph_physics::strength::StrengthSpec::JohnsonHolmquist2 { .. })
            && matches!(m.eos, EosSpec::IdealGas { .. } | EosSpec::StiffenedGas { .. })
        {
            return Err(c.fail(
                &format!("{mat_key}.strength.kind"),
                format!(
                    "material '{}': the johnson_holmquist2 strength law is for ceramics: it needs a \
                     solid EOS (kind = \"jh2\", its own polynomial, or \"mie_gruneisen\"), not a gas",
                    m.name
                ),
            ));
        }
        st.resolve(eos.and_then(|e| e.bulk_modulus()))
            .map_err(|e| fail("strength", e))?;
    }
    if let Some(d) = &m.damage {
        d.resolve(eos.as_ref()).map_err(|e| fail("damage", e))?;
    }
    if m.free_contact && m.strength.is_none() && m.damage.is_none() {
        return Err(c.fail(
            &format!("{mat_key}.free_contact"),
            format!(
                "material '{}': free_contact applies to solids; give it a strength or damage law",
                m.name
            ),
        ));
    }
    Ok(())
}

/// Checks an EOS table ([`check_eos_fields`]), then builds it, so that what only the model
/// can check (an unknown preset, a condition that joins preset and explicit values) is
/// reported with its file, line and key too.
fn check_eos(eos: &EosSpec, key: &str, c: &Checks<'_>) -> Result<(), SceneError> {
    use csph_physics::eos::EosError as E;
    check_eos_fields(eos, key, c)?;
    match eos.resolve() {
        Err(err @ E::UnknownPreset { .. }) => Err(c.fail(&format!("{key}.preset"), err.to_string())),
        Err(err @ (E::InvalidParameter { key: k, .. } | E::MissingParameter { key: k, .. })) => {
            Err(c.fail(&format!("{key}.{k}"), err.to_string()))
        }
        Err(err) => Err(c.fail(key, err.to_string())),
        Ok(_) => Ok(()),
    }
}

fn check_eos_fields(eos: &EosSpec, key: &str, c: &Checks<'_>) -> Result<(), SceneError> {
    let gamma_ok = |k: &str, g: f64| {
        if g.is_finite() && g > 1.0 {
            Ok(())
        } else {
            Err(c.fail(&format!("{key}.{k}"), format!("must be > 1, got {g}")))
        }
    };
    match eos {
        EosSpec::IdealGas { gamma } => gamma_ok("gamma", *gamma),
        EosSpec::StiffenedGas { gamma, p_inf, preset } => {
            if preset.is_none() && (gamma.is_none() || p_inf.is_none()) {
                return Err(c.fail(key, "stiffened_gas needs `preset` or both `gamma` and `p_inf`"));
            }
            if let Some(g) = gamma {
                gamma_ok("gamma", *g)?;
            }
            match p_inf {
                Some(p) => c.non_negative(&format!("{key}.p_inf"), *p),
                None => Ok(()),
            }
        }
        EosSpec::MieGruneisen {
            preset,
            rho0,
            c0,
            s,
            gamma0,
        } => {
            if preset.is_none() && [rho0, c0, s, gamma0].iter().any(|v| v.is_none()) {
                return Err(c.fail(
                    key,
                    "mie_gruneisen needs `preset` or all of `rho0`, `c0`, `s`, `gamma0`",
                ));
            }
            // A preset's values may be adjusted by explicit ones.
            for (name, value, positive) in [
                ("rho0", rho0, true),
                ("c0", c0, true),
                ("s", s, true),
                ("gamma0", gamma0, false),
            ] {
                if let Some(v) = value {
                    let k = format!("{key}.{name}");
                    if positive {
                        c.positive(&k, *v)?
                    } else {
                        c.non_negative(&k, *v)?
                    }
                }
            }
            Ok(())
        }
        EosSpec::Jh2 {
            preset,
            rho0,
            k1,
            k2,
            k3,
        } => {
            if preset.is_none() && [rho0, k1, k2, k3].iter().any(|v| v.is_none()) {
                return Err(c.fail(key, "jh2 needs `preset` or all of `rho0`, `k1`, `k2`, `k3`"));
            }
            // A preset's values may be adjusted by explicit ones.
            for (name, value, positive) in [
                ("rho0", rho0, true),
                ("k1", k1, true),
                ("k2", k2, false),
                ("k3", k3, false),
            ] {
                if let Some(v) = value {
                    let k = format!("{key}.{name}");
                    if positive {
                        c.positive(&k, *v)?
                    } else {
                        c.finite(&k, *v)?
                    }
                }
            }
            // The conditions that join values (K3 >= 0, and K2 >= 0 or K2² < 3 K1 K3 so that
            // dP/dρ > 0 under compression) may mix explicit and preset values: let the model
            // check them, so that the error still names the file, line and key. An unknown
            // preset is reported when the EOS is built, as for the other kinds.
            match eos.resolve() {
                Err(err @ csph_physics::eos::EosError::InvalidParameter { key: k, .. }) => {
                    Err(c.fail(&format!("{key}.{k}"), err.to_string()))
                }
                _ => Ok(()),
            }
        }
    }
}

// ------------------------------------------------------------------------------------------
// end of the stand-ins
// ------------------------------------------------------------------------------------------

/// `[[materials]]`: a named material.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Material {
    /// Unique name, referred to by regions.
    pub name: String,
    /// Equation of state.
    pub eos: EosSpec,
    /// Strength law (solids): `{ kind = "elastic_plastic" | "johnson_cook" |
    /// "johnson_holmquist2", ... }`. Absent: a fluid (no deviatoric stress).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub strength: Option<csph_physics::strength::StrengthSpec>,
    /// Damage / fracture law: `{ kind = "johnson_cook" | "spall" | "pair_density", ... }`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub damage: Option<csph_physics::damage::DamageSpec>,
    /// Solids: the interfaces of this material with other materials are free contacts that
    /// carry no tension and no shear (bodies that touch but are not welded: flyer and target,
    /// colliding bodies). Default false: bonded. Needs a strength or damage law.
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub free_contact: bool,
}

/// How a probe picks the particle it records.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ProbeKind {
    /// The particle nearest `at` at t = 0, followed for the whole run (Lagrangian: a free
    /// surface or a material interface, as a VISAR sees it).
    #[default]
    Particle,
    /// At each record the particle nearest the fixed point `at` (Eulerian).
    Point,
}

/// `[[sections]]`: a 2D section map of one field — its volume-weighted mean over the
/// particles in each bin of a plane (in 3D, of those within a slab about it), written as
/// `section_<name>_KKKKK.csv` and `.png` with each snapshot and `section_<name>_final.*` at the
/// end.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Section {
    /// Name (letters, digits, `_`, `-`), unique; used in the file names.
    pub name: String,
    /// The field: `rho`, `p`, `e`, `h`, `m`, `material`, `vx`, `vy`, `vz`, `speed`, and with
    /// solids `sigma_eq`, `eps_p`, `temperature`, `damage`, `failed`.
    pub field: String,
    /// 3D: the axis normal to the plane (0, 1 or 2); 2D: none (the plane is the domain).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub normal: Option<usize>,
    /// 3D: the plane's position along `normal`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub at: Option<f64>,
    /// 3D: the slab's thickness (> 0): particles with `|x_normal − at| ≤ thickness/2`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub thickness: Option<f64>,
    /// Bins along the two in-plane axes (each 1 ..= 1024: the picture is 1100 × 900 pixels) over the domain's extent.
    pub bins: [usize; 2],
    /// Colour scale (default: the map's own range); `min < max`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub min: Option<f64>,
    /// See `min`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub max: Option<f64>,
    /// The field's label with its unit on the colour bar, e.g. `"rho (kg/m^3)"`; default the
    /// field's name.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub label: Option<String>,
    /// The length unit on the axes, e.g. `"m"`; default none.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub length_unit: Option<String>,
}

/// `[[imports]]`: particles from a CSV file with a header row naming its columns (`#` lines
/// are skipped): `x` (and `y`, `z` up to the dimension), `rho`, `m`, and `e` or `p`, are
/// required; `vx`, `vy`, `vz` default to 0; `material` (an index into `[[materials]]`, as
/// `final.csv` writes it) unless the import names one material for all. Other columns are
/// ignored, so a `final.csv` imports as it is.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Import {
    /// The CSV file, relative to the scene file's folder (or absolute).
    pub file: String,
    /// Every particle is of this material (a `[[materials]]` name); default: the file's
    /// `material` column.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub material: Option<String>,
}

/// `[[ejecta]]`: the matter beyond a plane — mass, momentum, kinetic energy, velocities and a
/// mass histogram of the outward normal velocity — with each snapshot and at the end
/// (`ejecta_<name>.csv`, `ejecta_<name>_KKKKK.csv`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Ejecta {
    /// Name (letters, digits, `_`, `-`), unique; used in the file names.
    pub name: String,
    /// The plane's normal axis (0 .. dimension-1).
    pub axis: usize,
    /// The plane's position along `axis`.
    pub at: f64,
    /// Which side is the ejecta's: `above` (`x_axis > at`, default) or `below`.
    #[serde(default)]
    pub side: EjectaSide,
    /// Bins of the velocity histogram over `[0, v_max]`; default 50; 1 ..= 10 000.
    #[serde(default = "default_velocity_bins")]
    pub velocity_bins: usize,
    /// Top of the histogram (> 0); default the fastest particle's outward velocity.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub v_max: Option<f64>,
}

fn default_velocity_bins() -> usize {
    50
}

/// The ejecta side of a plane.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum EjectaSide {
    /// `x_axis > at`; the outward normal is `+e_axis`.
    #[default]
    Above,
    /// `x_axis < at`; the outward normal is `−e_axis`.
    Below,
}

/// Fields a section map can show in every scene.
pub const SECTION_FIELDS: [&str; 10] = ["rho", "p", "e", "h", "m", "material", "vx", "vy", "vz", "speed"];
/// Fields a section map can show in a scene with a strength or damage model.
pub const SECTION_SOLID_FIELDS: [&str; 5] = ["sigma_eq", "eps_p", "temperature", "damage", "failed"];

/// `[[probes]]`: a time history of one particle's state, written as `probe_<name>.csv` and
/// plotted in `probes.png`.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Probe {
    /// Name (letters, digits, `_`, `-`), unique; used in the file name.
    pub name: String,
    /// `particle` (default) or `point`.
    #[serde(default)]
    pub kind: ProbeKind,
    /// Position (dimension components).
    pub at: Vec<f64>,
    /// Only particles of this material are candidates (e.g. the window of a VISAR record).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub material: Option<String>,
    /// Simulated time between records; 0 = every step; default 0; >= 0.
    #[serde(default)]
    pub every: f64,
}

/// The shape a region fills.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum Shape {
    /// Axis-aligned box.
    Box {
        /// Lower corner.
        min: Vec<f64>,
        /// Upper corner.
        max: Vec<f64>,
    },
    /// Circular cylinder (3D; in 2D a box) along `axis`, from `base` (centre of one end) over
    /// `length`.
    Cylinder {
        /// Centre of the lower end face.
        base: Vec<f64>,
        /// Axis index the cylinder runs along (0, 1 or 2).
        axis: usize,
        /// Length along the axis, > 0.
        length: f64,
        /// Radius, > 0.
        radius: f64,
    },
    /// Ball (a disc in 2D, an interval in 1D), or a shell (a ring in 2D) with `inner_radius`.
    Sphere {
        /// Centre.
        center: Vec<f64>,
        /// Radius, > 0.
        radius: f64,
        /// Inner radius of a shell, in [0, radius); default none (a full ball).
        #[serde(default, skip_serializing_if = "Option::is_none")]
        inner_radius: Option<f64>,
    },
    /// The sites of the box `min`–`max` where a condition of position holds, e.g. a grooved
    /// surface `inside = "x <= 1e-3 + 5e-5*cos(2*pi*y/2e-4)"` ([`super::expr`]).
    Expression {
        /// The condition (a comparison of expressions of x, y, z).
        inside: ExprText,
        /// Lower corner of the box the shape lies in.
        min: Vec<f64>,
        /// Upper corner.
        max: Vec<f64>,
    },
    /// The sites in any of the shapes `of`.
    Union {
        /// The shapes (at least one).
        of: Vec<Shape>,
    },
    /// The sites in the first shape of `of` and in none of the others.
    Difference {
        /// The shape, then the shapes cut out of it (at least two in all).
        of: Vec<Shape>,
    },
    /// The sites in every shape of `of`.
    Intersection {
        /// The shapes (at least one).
        of: Vec<Shape>,
    },
}

impl Shape {
    /// Whether the point (first `dim` components used) lies in the closed shape.
    #[inline]
    pub fn contains(&self, x: &[f64; 3], dim: usize) -> bool {
        match self {
            Shape::Box { min, max } => (0..dim).all(|a| min[a] <= x[a] && x[a] <= max[a]),
            Shape::Sphere {
                center,
                radius,
                inner_radius,
            } => {
                let r2: f64 = (0..dim).map(|a| (x[a] - center[a]).powi(2)).sum();
                r2 <= radius * radius && inner_radius.is_none_or(|ri| r2 >= ri * ri)
            }
            Shape::Cylinder {
                base,
                axis,
                length,
                radius,
            } => {
                let along = x[*axis] - base[*axis];
                let r2: f64 = (0..dim).filter(|a| a != axis).map(|a| (x[a] - base[a]).powi(2)).sum();
                (0.0..=*length).contains(&along) && r2 <= radius * radius
            }
            Shape::Expression { inside, min, max } => {
                (0..dim).all(|a| min[a] <= x[a] && x[a] <= max[a])
                    // evaluated at the scene check; a NaN comparison is simply false
                    && inside.compiled.0.as_ref().is_some_and(|e| e.holds(x).unwrap_or(false))
            }
            Shape::Union { of } => of.iter().any(|s| s.contains(x, dim)),
            Shape::Difference { of } => match of.split_first() {
                Some((first, rest)) => first.contains(x, dim) && !rest.iter().any(|s| s.contains(x, dim)),
                None => false,
            },
            Shape::Intersection { of } => !of.is_empty() && of.iter().all(|s| s.contains(x, dim)),
        }
    }

    /// Lower and upper bounds of the shape on `axis`.
    #[inline]
    pub fn bounds(&self, axis: usize) -> (f64, f64) {
        match self {
            Shape::Box { min, max } => (min[axis], max[axis]),
            Shape::Sphere { center, radius, .. } => (center[axis] - radius, center[axis] + radius),
            Shape::Cylinder {
                base,
                axis: along,
                length,
                radius,
            } => {
                if axis == *along {
                    (base[axis], base[axis] + length)
                } else {
                    (base[axis] - radius, base[axis] + radius)
                }
            }
            Shape::Expression { min, max, .. } => (min[axis], max[axis]),
            Shape::Union { of } => of
                .iter()
                .map(|s| s.bounds(axis))
                .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), (lo, hi)| {
                    (a.min(lo), b.max(hi))
                }),
            Shape::Difference { of } => of.first().map_or((0.0, 0.0), |s| s.bounds(axis)),
            Shape::Intersection { of } => of
                .iter()
                .map(|s| s.bounds(axis))
                .fold((f64::NEG_INFINITY, f64::INFINITY), |(a, b), (lo, hi)| {
                    (a.max(lo), b.min(hi))
                }),
        }
    }
}

/// A velocity field that replaces a region's uniform velocity.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum VelocityField {
    /// `v = speed * r_hat` about `center` (Noh: speed < 0, toward the centre).
    Radial {
        /// Centre.
        center: Vec<f64>,
        /// Radial speed (negative: inward).
        speed: f64,
    },
}

/// A density field that replaces a region's uniform density: `ρ(x) = rho + δρ(x)`. The
/// lattice is the region's (uniform spacing), so the particle masses follow `ρ(x)`; with `p`
/// given, every particle gets the energy of that pressure at its own density.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum DensityField {
    /// `δρ = amplitude · sin(wavenumber · x[axis] + phase)` (Shu & Osher's entropy wave:
    /// amplitude 0.2, wavenumber 5).
    Sine {
        /// Amplitude, |amplitude| < rho (the density stays positive).
        amplitude: f64,
        /// Wavenumber (radians per unit length).
        wavenumber: f64,
        /// Axis the wave varies along; default 0.
        #[serde(default)]
        axis: usize,
        /// Phase (radians); default 0.
        #[serde(default)]
        phase: f64,
    },
}

impl DensityField {
    /// The density at `x` of a region whose base density is `rho`.
    pub fn density(&self, rho: f64, x: &[f64; 3]) -> f64 {
        match self {
            DensityField::Sine {
                amplitude,
                wavenumber,
                axis,
                phase,
            } => rho + amplitude * (wavenumber * x[*axis] + phase).sin(),
        }
    }
}

/// A vortex that sets a region's velocity and pressure (2D only).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum Vortex {
    /// Gresho–Chan vortex (see [`super::setup::gresho_vortex`]).
    Gresho {
        /// Centre of the vortex.
        center: Vec<f64>,
    },
}

/// `[[regions]]`: a shape filled with one material in a uniform (or field-given) state.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Region {
    /// Optional name, for messages.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub name: Option<String>,
    /// Name of a `[[materials]]` entry.
    pub material: String,
    /// The shape filled.
    pub shape: Shape,
    /// This region's spacing = `lattice.spacing * spacing_scale`; default 1; > 0.
    #[serde(default = "one")]
    pub spacing_scale: f64,
    /// Density, > 0 (or `fields.rho`).
    #[serde(default = "not_given", skip_serializing_if = "is_not_given")]
    pub rho: f64,
    /// Pressure (exactly one of `p`, `e`; neither with a vortex).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub p: Option<f64>,
    /// Specific internal energy (exactly one of `p`, `e`; neither with a vortex).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub e: Option<f64>,
    /// Uniform velocity (filled in with zeros).
    #[serde(default)]
    pub velocity: Vec<f64>,
    /// Velocity field replacing `velocity`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub velocity_field: Option<VelocityField>,
    /// Vortex setting velocity and pressure.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub vortex: Option<Vortex>,
    /// Density field replacing the uniform `rho` ([`DensityField`]).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub density_field: Option<DensityField>,
    /// Initial fields as expressions of position ([`Fields`]).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub fields: Option<Fields>,
}

fn not_given() -> f64 {
    f64::NAN
}

fn is_not_given(v: &f64) -> bool {
    v.is_nan()
}

/// An expression of position as written in a scene file ([`super::expr`]), with its compiled
/// form (filled in by the scene check).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(from = "String", into = "String")]
pub struct ExprText {
    /// As written.
    pub text: String,
    /// Compiled by the scene check.
    pub compiled: Compiled,
}

impl ExprText {
    /// Compiles the text, and tries it once at `x` with `try_at` (an unknown name, or a result
    /// of the wrong kind, is an error here rather than a wrong field or an empty shape); an
    /// error names `key` and the column in the expression.
    fn compile(
        &mut self,
        key: &str,
        x: &[f64; 3],
        try_at: impl Fn(&Expr, &[f64; 3]) -> Result<(), super::expr::ExprError>,
        c: &Checks<'_>,
    ) -> Result<(), SceneError> {
        let text = &self.text;
        let fail = |e: super::expr::ExprError| c.fail(key, format!("'{text}': {e}"));
        let expr = Expr::parse(text).map_err(fail)?;
        try_at(&expr, x).map_err(fail)?;
        self.compiled.0 = Some(expr);
        Ok(())
    }
}

impl From<String> for ExprText {
    fn from(text: String) -> Self {
        ExprText {
            text,
            compiled: Compiled::default(),
        }
    }
}

impl From<ExprText> for String {
    fn from(e: ExprText) -> Self {
        e.text
    }
}

/// `[regions.fields]`: a region's initial state as expressions of position (`x`, `y`, `z`),
/// each replacing the uniform value: `rho` (the lattice stays the region's, so the particle
/// masses follow ρ(x)), one of `p` and `e` (instead of the region's `p` or `e`), and velocity
/// components `vx`, `vy`, `vz` (over the region's `velocity`).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Fields {
    /// Density, > 0 everywhere (then the region gives no `rho`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub rho: Option<ExprText>,
    /// Pressure (then the region gives neither `p` nor `e`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub p: Option<ExprText>,
    /// Specific internal energy (then the region gives neither `p` nor `e`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub e: Option<ExprText>,
    /// Velocity along x.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub vx: Option<ExprText>,
    /// Velocity along y.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub vy: Option<ExprText>,
    /// Velocity along z.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub vz: Option<ExprText>,
}

impl Fields {
    /// The given fields, mutable (for the scene check to compile them).
    fn given_mut(&mut self) -> impl Iterator<Item = (&'static str, &mut ExprText)> {
        [
            ("rho", &mut self.rho),
            ("p", &mut self.p),
            ("e", &mut self.e),
            ("vx", &mut self.vx),
            ("vy", &mut self.vy),
            ("vz", &mut self.vz),
        ]
        .into_iter()
        .filter_map(|(n, f)| f.as_mut().map(|f| (n, f)))
    }
}

impl Region {
    /// `'name' (regions[i])`, or `regions[i]` for an unnamed region, for messages.
    pub fn label(&self, index: usize) -> String {
        match &self.name {
            Some(n) => format!("'{n}' (regions[{index}])"),
            None => format!("regions[{index}]"),
        }
    }
}

/// `[[energy_injections]]`: Sedov-type point energy, added after the regions are filled.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EnergyInjection {
    /// Centre.
    pub center: Vec<f64>,
    /// Total internal energy added, > 0 (per unit length in 2D, per unit area in 1D).
    pub energy: f64,
    /// Spreading radius, >= 0; default 0 (the nearest particle(s) only).
    #[serde(default)]
    pub radius: f64,
}

/// `[output]`: what the run writes.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Output {
    /// Simulated time between VTK snapshots; 0 = none; default 0; >= 0.
    #[serde(default)]
    pub snapshot_every: f64,
    /// 1D profile CSV with each snapshot; default true.
    #[serde(default = "yes")]
    pub profiles: bool,
    /// Final particle CSV; default true.
    #[serde(default = "yes")]
    pub final_csv: bool,
    /// Largest relative drift of the total energy (kinetic + internal + the walls'
    /// potential) a run may end with; above it the run fails (non-zero exit, its outputs
    /// and summary kept); default 0.05; > 0.
    #[serde(default = "default_max_energy_drift")]
    pub max_energy_drift: f64,
    /// Fragment tables: the connected bodies (friends-of-friends over intact bonds) with each
    /// snapshot (`fragments_KKKKK.csv`) and of the final state (`fragments_final.csv`, and a
    /// `fragments` entry in the summary); default false.
    #[serde(default)]
    pub fragments: bool,
    /// Bodies of at least this many particles are counted in the summary's
    /// `bodies_at_least_min`; default 1; >= 1.
    #[serde(default = "default_fragment_min")]
    pub fragment_min_particles: usize,
}

fn default_fragment_min() -> usize {
    1
}

fn default_max_energy_drift() -> f64 {
    0.05
}

impl Default for Output {
    fn default() -> Self {
        Output {
            snapshot_every: 0.0,
            profiles: true,
            final_csv: true,
            max_energy_drift: default_max_energy_drift(),
            fragments: false,
            fragment_min_particles: default_fragment_min(),
        }
    }
}

/// A primitive state `(rho, u, p)` of a Riemann problem.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PrimitiveState {
    /// Density, > 0.
    pub rho: f64,
    /// Velocity.
    pub u: f64,
    /// Pressure, >= 0.
    pub p: f64,
}

/// `[exact]`: the reference solution a scene is compared with.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum Exact {
    /// Exact ideal-gas Riemann problem (Toro 2009, ch. 4).
    Riemann {
        /// Adiabatic index, > 1.
        gamma: f64,
        /// State left of the diaphragm.
        left: PrimitiveState,
        /// State right of the diaphragm.
        right: PrimitiveState,
        /// Diaphragm position; default 0.
        #[serde(default)]
        x0: f64,
        /// Range of x over which errors are measured.
        #[serde(default, skip_serializing_if = "Option::is_none")]
        window: Option<[f64; 2]>,
    },
    /// Sedov–Taylor point blast.
    Sedov {
        /// Adiabatic index, > 1.
        gamma: f64,
        /// Blast energy, > 0.
        energy: f64,
        /// Ambient density, > 0.
        rho0: f64,
        /// Blast centre.
        center: Vec<f64>,
        /// Range of radius over which errors are measured.
        #[serde(default, skip_serializing_if = "Option::is_none")]
        window: Option<[f64; 2]>,
    },
    /// Noh implosion.
    Noh {
        /// Adiabatic index, > 1.
        gamma: f64,
        /// Initial density, > 0.
        rho0: f64,
        /// Radial inflow speed (negative: inward).
        speed: f64,
        /// Centre.
        center: Vec<f64>,
        /// Range of radius over which errors are measured.
        #[serde(default, skip_serializing_if = "Option::is_none")]
        window: Option<[f64; 2]>,
    },
    /// Steady Gresho–Chan vortex (the initial state is the solution).
    Gresho {
        /// Centre.
        center: Vec<f64>,
        /// Range of radius over which errors are measured.
        #[serde(default, skip_serializing_if = "Option::is_none")]
        window: Option<[f64; 2]>,
    },
    /// Shocked state of a linear `Us = c0 + s up` Hugoniot (piston or wall impact).
    Hugoniot {
        /// Unshocked density, > 0.
        rho0: f64,
        /// Bulk sound speed, > 0.
        c0: f64,
        /// Hugoniot slope, >= 0.
        s: f64,
        /// Particle-velocity jump across the shock, > 0.
        up: f64,
        /// Range of x over which errors are measured.
        #[serde(default, skip_serializing_if = "Option::is_none")]
        window: Option<[f64; 2]>,
    },
    /// Symmetric plate impact of an elastic–perfectly-plastic Mie–Grüneisen solid in uniaxial
    /// strain (1D): elastic precursor at the HEL and plastic shock
    /// ([`csph_physics::exact::elastic_plastic::PlateImpact`]), centre-of-mass frame, impact
    /// plane at x = 0, target on x > 0.
    PlateImpact {
        /// Reference density, > 0.
        rho0: f64,
        /// Bulk sound speed, > 0.
        c0: f64,
        /// Hugoniot slope, >= 0.
        s: f64,
        /// Grüneisen coefficient, >= 0.
        gamma0: f64,
        /// Shear modulus, > 0.
        shear_modulus: f64,
        /// Yield stress, > 0.
        yield_stress: f64,
        /// Relative impact speed, > 0 (each plate at ±V/2).
        impact_speed: f64,
        /// Range of x over which errors are measured.
        #[serde(default, skip_serializing_if = "Option::is_none")]
        window: Option<[f64; 2]>,
    },
}

impl Exact {
    /// The adiabatic index of an ideal-gas reference (Riemann, Sedov, Noh).
    pub fn gamma(&self) -> Option<f64> {
        match self {
            Exact::Riemann { gamma, .. } | Exact::Sedov { gamma, .. } | Exact::Noh { gamma, .. } => Some(*gamma),
            _ => None,
        }
    }

    /// The measurement window, if given.
    #[inline]
    pub fn window(&self) -> Option<[f64; 2]> {
        match self {
            Exact::Riemann { window, .. }
            | Exact::Sedov { window, .. }
            | Exact::Noh { window, .. }
            | Exact::Gresho { window, .. }
            | Exact::Hugoniot { window, .. }
            | Exact::PlateImpact { window, .. } => *window,
        }
    }
}

/// The most snapshots a run may write (`t_end / output.snapshot_every`).
pub const MAX_SNAPSHOTS: usize = 10_000;

/// Semantic checks, each naming the key that breaks it.
struct Checks<'a> {
    src: &'a SourceMap,
}

impl Checks<'_> {
    fn fail(&self, key: &str, message: impl Into<String>) -> SceneError {
        self.src.error(ErrorKind::Invalid, key, message)
    }
    fn finite(&self, key: &str, v: f64) -> Result<(), SceneError> {
        if v.is_finite() {
            Ok(())
        } else {
            Err(self.fail(key, format!("must be finite, got {v}")))
        }
    }
    /// `KEY.name` names a file: non-empty letters, digits, `_` or `-`, and not one of
    /// `earlier` (the names before it in the same list).
    fn file_name(&self, key: &str, what: &str, name: &str, earlier: &[&str]) -> Result<(), SceneError> {
        if name.is_empty()
            || !name
                .chars()
                .all(|ch| ch.is_ascii_alphanumeric() || ch == '_' || ch == '-')
        {
            return Err(self.fail(
                &format!("{key}.name"),
                format!("'{name}' must be non-empty letters, digits, '_' or '-' (it names a file)"),
            ));
        }
        if let Some(j) = earlier.iter().position(|o| *o == name) {
            let list = key.split('[').next().unwrap_or(key);
            return Err(self.fail(
                &format!("{key}.name"),
                format!("{what} name '{name}' is already used by {list}[{j}]"),
            ));
        }
        Ok(())
    }

    /// Exactly one of `{key}.p` (pressure) and `{key}.e` (specific internal energy), finite.
    fn p_or_e(&self, key: &str, p: Option<f64>, e: Option<f64>) -> Result<(), SceneError> {
        match (p, e) {
            (Some(_), Some(_)) => Err(self.fail(&format!("{key}.e"), "give exactly one of `p` or `e`, not both")),
            (None, None) => Err(self.fail(
                &format!("{key}.p"),
                "give exactly one of `p` (pressure) or `e` (specific internal energy)",
            )),
            (Some(v), None) => self.finite(&format!("{key}.p"), v),
            (None, Some(v)) => self.finite(&format!("{key}.e"), v),
        }
    }

    fn positive(&self, key: &str, v: f64) -> Result<(), SceneError> {
        if v.is_finite() && v > 0.0 {
            Ok(())
        } else {
            Err(self.fail(key, format!("must be finite and > 0, got {v}")))
        }
    }
    fn non_negative(&self, key: &str, v: f64) -> Result<(), SceneError> {
        if v.is_finite() && v >= 0.0 {
            Ok(())
        } else {
            Err(self.fail(key, format!("must be finite and >= 0, got {v}")))
        }
    }
    fn vector(&self, key: &str, v: &[f64], dim: usize) -> Result<(), SceneError> {
        if v.len() != dim {
            return Err(self.fail(
                key,
                format!("must have {dim} component(s) (dimension = {dim}), got {}", v.len()),
            ));
        }
        match v.iter().position(|c| !c.is_finite()) {
            Some(i) => Err(self.fail(key, format!("component {i} is not finite: {}", v[i]))),
            None => Ok(()),
        }
    }
    fn window(&self, key: &str, w: Option<[f64; 2]>) -> Result<(), SceneError> {
        match w {
            Some([a, b]) if !(a.is_finite() && b.is_finite() && a < b) => {
                Err(self.fail(key, format!("must be [low, high] with low < high, got [{a}, {b}]")))
            }
            _ => Ok(()),
        }
    }
}

/// The standard normal distribution function (Abramowitz & Stegun 7.1.26 for erf, error
/// below 1.5e-7: enough to judge how much of a distribution a truncation keeps).
fn normal_cdf(z: f64) -> f64 {
    let x = z.abs() / std::f64::consts::SQRT_2;
    let t = 1.0 / (1.0 + 0.327_591_1 * x);
    let poly =
        t * (0.254_829_592 + t * (-0.284_496_736 + t * (1.421_413_741 + t * (-1.453_152_027 + t * 1.061_405_429))));
    let erf = 1.0 - poly * (-x * x).exp();
    if z >= 0.0 { 0.5 * (1.0 + erf) } else { 0.5 * (1.0 - erf) }
}

/// Formats a vector for messages.
fn vec_text(v: &[f64]) -> String {
    let parts: Vec<String> = v.iter().map(|x| x.to_string()).collect();
    format!("[{}]", parts.join(", "))
}

impl Scene {
    /// Every material of the run, by index: the `[[materials]]`, then one copy per body of
    /// each packing (in packing order), named `material#k` with `k` counted over all bodies.
    pub fn material_list(&self) -> std::borrow::Cow<'_, [Material]> {
        if self.packed.is_empty() {
            return std::borrow::Cow::Borrowed(&self.materials);
        }
        let mut all = self.materials.clone();
        let mut k = 0usize;
        for (p, packed) in self.packings.iter().zip(&self.packed) {
            let Some(base) = self.materials.iter().find(|m| m.name == p.material) else {
                continue;
            };
            for _ in &packed.bodies {
                let mut m = base.clone();
                m.name = format!("{}#{k}", base.name);
                all.push(m);
                k += 1;
            }
        }
        std::borrow::Cow::Owned(all)
    }

    /// The material indices a scene's material name stands for, as half-open ranges: its own
    /// and those of the bodies of every packing of it (each body carries a copy). Empty for
    /// an unknown name.
    pub fn material_indices(&self, name: &str) -> Vec<(u16, u16)> {
        let mut set = Vec::new();
        if let Some(k) = self.materials.iter().position(|x| x.name == name) {
            set.push((k as u16, k as u16 + 1));
        }
        for (k, (p, packed)) in self.packings.iter().zip(&self.packed).enumerate() {
            if p.material == name && !packed.bodies.is_empty() {
                let first = self.first_body_material(k) as u16;
                set.push((first, first + packed.bodies.len() as u16));
            }
        }
        set
    }

    /// The material index of the first body of packing `k`.
    pub fn first_body_material(&self, k: usize) -> usize {
        self.materials.len() + self.packed[..k].iter().map(|p| p.bodies.len()).sum::<usize>()
    }

    /// Checks the `[[packings]]` and generates their bodies into `self.packed`.
    fn resolve_packings(&mut self, c: &Checks<'_>, written: &SourceMap) -> Result<(), SceneError> {
        use super::packing::{Sizes, generate};
        let dim = self.dimension;
        let domain = self.domain.clone();
        let slack = 1e-9 * (0..dim).map(|a| domain.length(a)).fold(0.0, f64::max);
        let spacing = self.lattice.spacing;
        let mut packed = Vec::with_capacity(self.packings.len());
        let mut materials = self.materials.len();
        for (i, p) in self.packings.iter_mut().enumerate() {
            let key = format!("packings[{i}]");
            if dim == 1 {
                return Err(c.fail(&key, "packings are for dimension = 2 (discs) or 3 (spheres)"));
            }
            if !self.materials.iter().any(|m| m.name == p.material) {
                let known: Vec<String> = self.materials.iter().map(|m| format!("'{}'", m.name)).collect();
                return Err(c.fail(
                    &format!("{key}.material"),
                    format!(
                        "unknown material '{}'; known materials: {}",
                        p.material,
                        known.join(", ")
                    ),
                ));
            }
            c.vector(&format!("{key}.min"), &p.min, dim)?;
            c.vector(&format!("{key}.max"), &p.max, dim)?;
            for a in 0..dim {
                if p.min[a] >= p.max[a] {
                    return Err(c.fail(
                        &format!("{key}.max"),
                        format!("max[{a}] = {} must exceed min[{a}] = {}", p.max[a], p.min[a]),
                    ));
                }
                if p.min[a] < domain.min[a] - slack || p.max[a] > domain.max[a] + slack {
                    return Err(c.fail(
                        &format!("{key}.max"),
                        format!(
                            "the box spans [{}, {}] on axis {a}, outside the domain [{}, {}]",
                            p.min[a], p.max[a], domain.min[a], domain.max[a]
                        ),
                    ));
                }
            }
            c.positive(&format!("{key}.rho"), p.rho)?;
            let fraction = match (p.fraction, p.mass_loading, p.carrier_rho) {
                (Some(_), Some(_), _) => {
                    return Err(c.fail(
                        &format!("{key}.mass_loading"),
                        "give one of `fraction` and `mass_loading`, not both",
                    ));
                }
                (None, None, _) => {
                    return Err(c.src.error(
                        ErrorKind::MissingKey,
                        &key,
                        "missing `fraction` (the bodies' volume over the box's) or `mass_loading`",
                    ));
                }
                (Some(f), None, carrier) => {
                    if carrier.is_some() {
                        return Err(c.fail(&format!("{key}.carrier_rho"), "carrier_rho goes with mass_loading"));
                    }
                    f
                }
                (None, Some(eta), carrier) => {
                    c.positive(&format!("{key}.mass_loading"), eta)?;
                    let Some(rc) = carrier else {
                        return Err(c.src.error(
                            ErrorKind::MissingKey,
                            &format!("{key}.carrier_rho"),
                            "missing `carrier_rho`: the density of the carrier the loading is relative to",
                        ));
                    };
                    c.positive(&format!("{key}.carrier_rho"), rc)?;
                    eta * rc / (p.rho + eta * rc)
                }
            };
            if !(fraction.is_finite() && fraction > 0.0 && fraction < 1.0) {
                return Err(c.fail(
                    &format!("{key}.fraction"),
                    format!("must lie in (0, 1) (the bodies' volume over the box's), got {fraction}"),
                ));
            }
            let sizes = match (p.radius, &p.radius_distribution) {
                (Some(_), Some(_)) => {
                    return Err(c.fail(
                        &format!("{key}.radius_distribution"),
                        "give one of `radius` and `radius_distribution`, not both",
                    ));
                }
                (None, None) => {
                    return Err(c.src.error(
                        ErrorKind::MissingKey,
                        &key,
                        "missing `radius` (one radius for every body) or `radius_distribution`",
                    ));
                }
                (Some(r), None) => {
                    c.positive(&format!("{key}.radius"), r)?;
                    Sizes::One(r)
                }
                (None, Some(d)) => {
                    let dk = format!("{key}.radius_distribution");
                    let (lo, hi) = match d {
                        RadiusDistribution::Uniform { min, max } => (*min, *max),
                        RadiusDistribution::LogNormal {
                            median,
                            sigma,
                            min,
                            max,
                            ..
                        } => {
                            c.positive(&format!("{dk}.median"), *median)?;
                            c.non_negative(&format!("{dk}.sigma"), *sigma)?;
                            if !(*min..=*max).contains(median) && *sigma == 0.0 {
                                return Err(c.fail(
                                    &format!("{dk}.median"),
                                    "with sigma = 0 the median must lie in [min, max]",
                                ));
                            }
                            (*min, *max)
                        }
                    };
                    c.positive(&format!("{dk}.min"), lo)?;
                    c.positive(&format!("{dk}.max"), hi)?;
                    if hi < lo {
                        return Err(c.fail(&format!("{dk}.max"), format!("max = {hi} is below min = {lo}")));
                    }
                    if let RadiusDistribution::LogNormal { median, sigma, .. } = d {
                        // the truncation must keep a fair share of the distribution, or
                        // drawing (redrawing outside [min, max]) would not end
                        let z = |r: f64| (r / median).ln() / sigma.max(f64::MIN_POSITIVE);
                        let share = normal_cdf(z(hi)) - normal_cdf(z(lo));
                        if *sigma > 0.0 && share < 1e-3 {
                            return Err(c.fail(
                                &dk,
                                format!("[min, max] keeps only {share:.1e} of the log-normal distribution"),
                            ));
                        }
                    }
                    Sizes::Drawn(d.clone())
                }
            };
            let smallest = match &sizes {
                Sizes::One(r) => *r,
                Sizes::Drawn(d) => d.smallest(),
            };
            if smallest < spacing {
                return Err(c.fail(
                    &format!(
                        "{key}.{}",
                        if p.radius.is_some() {
                            "radius"
                        } else {
                            "radius_distribution.min"
                        }
                    ),
                    format!(
                        "a body of radius {smallest} is less than one lattice spacing ({spacing}) in radius: \
                         give it at least a few particles across"
                    ),
                ));
            }
            let gap = p.gap.unwrap_or(spacing);
            c.non_negative(&format!("{key}.gap"), gap)?;
            p.gap = Some(gap);
            let axis = p.axis.unwrap_or(dim - 1);
            if axis >= dim {
                return Err(c.fail(
                    &format!("{key}.axis"),
                    format!("axis {axis} does not exist in dimension {dim}"),
                ));
            }
            if p.method == PackingMethod::Ballistic {
                p.axis = Some(axis);
            }
            c.positive(&format!("{key}.rho"), p.rho)?;
            c.p_or_e(&key, p.p, p.e)?;
            if p.velocity.is_empty() && !written.contains(&format!("{key}.velocity")) {
                p.velocity = vec![0.0; dim];
            } else {
                c.vector(&format!("{key}.velocity"), &p.velocity, dim)?;
            }
            let geo = p.geometry(dim, gap, &domain);
            let made = generate(p.method, geo, &sizes, fraction, p.seed, axis, p.towards).map_err(|(at, why)| {
                let at = match at {
                    "radius" if p.radius.is_none() => "radius_distribution.max",
                    other => other,
                };
                c.fail(&format!("{key}.{at}"), format!("{}: {why}", p.label(i)))
            })?;
            materials += made.bodies.len();
            if materials > u16::MAX as usize {
                return Err(c.fail(
                    &key,
                    format!(
                        "{} brings the materials (one per body) to {materials}, more than {}",
                        p.label(i),
                        u16::MAX
                    ),
                ));
            }
            packed.push(made);
        }
        self.packed = packed;
        Ok(())
    }

    /// Checks every semantic rule and fills in the defaults that depend on other keys.
    /// `written` maps the document as deserialised (after `--set`), to tell keys written from
    /// defaulted ones; `None` when it is the file itself.
    pub(crate) fn resolve(&mut self, written: Option<&SourceMap>) -> Result<(), SceneError> {
        let source = std::mem::take(&mut self.source);
        let result = self.resolve_with(&source, written.unwrap_or(&source));
        self.source = source;
        result
    }

    fn resolve_with(&mut self, src: &SourceMap, written: &SourceMap) -> Result<(), SceneError> {
        let c = Checks { src };
        let dim = self.dimension;
        if !(1..=3).contains(&dim) {
            return Err(c.fail("dimension", format!("must be 1, 2 or 3, got {dim}")));
        }
        c.positive("t_end", self.t_end)?;
        self.resolve_method(&c, written)?;

        // Domain.
        let d = &mut self.domain;
        c.vector("domain.min", &d.min, dim)?;
        c.vector("domain.max", &d.max, dim)?;
        if let Some(a) = (0..dim).find(|&a| d.min[a] >= d.max[a]) {
            return Err(c.fail(
                "domain.max",
                format!(
                    "domain.max[{a}] = {} must exceed domain.min[{a}] = {}",
                    d.max[a], d.min[a]
                ),
            ));
        }
        if d.periodic.is_empty() && !written.contains("domain.periodic") {
            d.periodic = vec![false; dim];
        } else if d.periodic.len() != dim {
            return Err(c.fail(
                "domain.periodic",
                format!("must have {dim} flag(s) (dimension = {dim}), got {}", d.periodic.len()),
            ));
        }
        let domain = self.domain.clone();
        let slack = 1e-9 * (0..dim).map(|a| domain.length(a)).fold(0.0, f64::max);
        let inside = |x: f64, a: usize| x >= domain.min[a] - slack && x <= domain.max[a] + slack;

        // Lattice.
        c.positive("lattice.spacing", self.lattice.spacing)?;
        match self.lattice.kind {
            LatticeKind::Hexagonal if dim == 1 => {
                return Err(c.fail(
                    "lattice.kind",
                    "\"hexagonal\" is for dimension = 2 (close-packed rows) or 3 (face-centred cubic), got dimension = 1",
                ));
            }
            LatticeKind::Polar if dim == 1 => {
                return Err(c.fail(
                    "lattice.kind",
                    "\"polar\" is for dimension = 2 (sphere regions) or 3 (cylinder regions), got dimension = 1"
                        .to_string(),
                ));
            }
            _ => {}
        }

        // Walls.
        for (i, w) in self.walls.iter_mut().enumerate() {
            let key = format!("walls[{i}]");
            if w.axis >= dim {
                return Err(c.fail(
                    &format!("{key}.axis"),
                    format!("must be in 0..{dim} (dimension = {dim}), got {}", w.axis),
                ));
            }
            if domain.periodic[w.axis] {
                return Err(c.fail(
                    &format!("{key}.axis"),
                    format!("axis {} is periodic (domain.periodic); a wall cannot close it", w.axis),
                ));
            }
            let position = w.plane(&domain);
            c.finite(&format!("{key}.position"), position)?;
            if !inside(position, w.axis) {
                return Err(c.fail(
                    &format!("{key}.position"),
                    format!(
                        "{position} lies outside the domain [{}, {}] on axis {}",
                        domain.min[w.axis], domain.max[w.axis], w.axis
                    ),
                ));
            }
            w.position = Some(position);
            c.positive(&format!("{key}.stiffness"), w.stiffness)?;
            c.positive(&format!("{key}.range"), w.range)?;
            if w.velocity.is_some() && w.velocity_table.is_some() {
                return Err(c.fail(
                    &format!("{key}.velocity_table"),
                    "give one of velocity and velocity_table, not both",
                ));
            }
            if let Some(u) = w.velocity {
                c.finite(&format!("{key}.velocity"), u)?;
            }
            if let Some(rows) = &w.velocity_table {
                let k = format!("{key}.velocity_table");
                if rows.is_empty() {
                    return Err(c.fail(&k, "needs at least one row [t, u]"));
                }
                for (r, row) in rows.iter().enumerate() {
                    c.finite(&format!("{k}[{r}]"), row[0])?;
                    c.finite(&format!("{k}[{r}]"), row[1])?;
                    if row[0] < 0.0 {
                        return Err(c.fail(&format!("{k}[{r}]"), format!("time {} is negative", row[0])));
                    }
                    if r > 0 && row[0] <= rows[r - 1][0] {
                        return Err(c.fail(
                            &format!("{k}[{r}]"),
                            format!("times must increase strictly: {} follows {}", row[0], rows[r - 1][0]),
                        ));
                    }
                }
            }
        }

        // Materials.
        if self.materials.is_empty() {
            return Err(c.fail("materials", "at least one [[materials]] entry is needed"));
        }
        for (i, m) in self.materials.iter().enumerate() {
            if let Some(j) = self.materials[..i].iter().position(|o| o.name == m.name) {
                return Err(c.fail(
                    &format!("materials[{i}].name"),
                    format!("material name '{}' is already used by materials[{j}]", m.name),
                ));
            }
            check_eos(&m.eos, &format!("materials[{i}].eos"), &c)?;
            check_solid_models(m, &format!("materials[{i}]"), &c)?;
        }

        // Section maps.
        let solids = self
            .materials
            .iter()
            .any(|m| m.strength.is_some() || m.damage.is_some());
        for (i, sec) in self.sections.iter().enumerate() {
            let key = format!("sections[{i}]");
            let earlier: Vec<&str> = self.sections[..i].iter().map(|o| o.name.as_str()).collect();
            c.file_name(&key, "section", &sec.name, &earlier)?;
            let known = SECTION_FIELDS.contains(&sec.field.as_str())
                || (solids && SECTION_SOLID_FIELDS.contains(&sec.field.as_str()));
            if !known || (sec.field == "vz" && dim < 3) || (sec.field == "vy" && dim < 2) {
                let mut all: Vec<&str> = SECTION_FIELDS.to_vec();
                if solids {
                    all.extend(SECTION_SOLID_FIELDS);
                }
                return Err(c.fail(
                    &format!("{key}.field"),
                    format!(
                        "'{}' is not a field of this scene{}; one of: {}",
                        sec.field,
                        if SECTION_SOLID_FIELDS.contains(&sec.field.as_str()) {
                            " (it needs a strength or damage model)"
                        } else {
                            ""
                        },
                        all.join(", ")
                    ),
                ));
            }
            if sec.bins.iter().any(|&b| b == 0 || b > 1024) {
                return Err(c.fail(
                    &format!("{key}.bins"),
                    format!("{:?}: each must lie in 1 ..= 1024", sec.bins),
                ));
            }
            match dim {
                1 => return Err(c.fail(&key, "a section map needs a 2D or 3D scene (1D: use the profiles)")),
                2 => {
                    for (k, given) in [
                        ("normal", sec.normal.is_some()),
                        ("at", sec.at.is_some()),
                        ("thickness", sec.thickness.is_some()),
                    ] {
                        if given {
                            return Err(c.fail(
                                &format!("{key}.{k}"),
                                "a 2D scene's section is the domain itself: leave it out",
                            ));
                        }
                    }
                }
                _ => {
                    let Some(n) = sec.normal else {
                        return Err(c.fail(
                            &format!("{key}.normal"),
                            "missing: the axis normal to the plane (0, 1 or 2)",
                        ));
                    };
                    if n > 2 {
                        return Err(c.fail(&format!("{key}.normal"), format!("{n}: must be 0, 1 or 2")));
                    }
                    let Some(at) = sec.at else {
                        return Err(c.fail(&format!("{key}.at"), "missing: the plane's position along the normal"));
                    };
                    if !inside(at, n) {
                        return Err(c.fail(
                            &format!("{key}.at"),
                            format!("{at:e} lies outside the domain along axis {n}"),
                        ));
                    }
                    let Some(t) = sec.thickness else {
                        return Err(c.fail(&format!("{key}.thickness"), "missing: the slab's thickness (> 0)"));
                    };
                    c.positive(&format!("{key}.thickness"), t)?;
                }
            }
            if let (Some(lo), Some(hi)) = (sec.min, sec.max)
                && lo >= hi
            {
                return Err(c.fail(&format!("{key}.max"), format!("{hi:e}: must exceed min = {lo:e}")));
            }
            for (k, v) in [("min", sec.min), ("max", sec.max)] {
                if let Some(v) = v
                    && !v.is_finite()
                {
                    return Err(c.fail(&format!("{key}.{k}"), format!("{v}: must be finite")));
                }
            }
        }

        // Ejecta planes.
        for (i, ej) in self.ejecta.iter().enumerate() {
            let key = format!("ejecta[{i}]");
            let earlier: Vec<&str> = self.ejecta[..i].iter().map(|o| o.name.as_str()).collect();
            c.file_name(&key, "ejecta", &ej.name, &earlier)?;
            if ej.axis >= dim {
                return Err(c.fail(
                    &format!("{key}.axis"),
                    format!("{}: must be below the dimension {dim}", ej.axis),
                ));
            }
            if !inside(ej.at, ej.axis) {
                return Err(c.fail(
                    &format!("{key}.at"),
                    format!("{:e} lies outside the domain along axis {}", ej.at, ej.axis),
                ));
            }
            if ej.velocity_bins == 0 || ej.velocity_bins > 10_000 {
                return Err(c.fail(
                    &format!("{key}.velocity_bins"),
                    format!("{}: must lie in 1 ..= 10000", ej.velocity_bins),
                ));
            }
            if let Some(v) = ej.v_max {
                c.positive(&format!("{key}.v_max"), v)?;
            }
        }

        // Probes.
        for (i, pr) in self.probes.iter().enumerate() {
            let key = format!("probes[{i}]");
            let earlier: Vec<&str> = self.probes[..i].iter().map(|o| o.name.as_str()).collect();
            c.file_name(&key, "probe", &pr.name, &earlier)?;
            c.vector(&format!("{key}.at"), &pr.at, self.dimension)?;
            c.non_negative(&format!("{key}.every"), pr.every)?;
            if let Some(m) = &pr.material {
                if !self.materials.iter().any(|x| &x.name == m) {
                    return Err(c.fail(&format!("{key}.material"), format!("unknown material '{m}'")));
                }
                if !self.regions.iter().any(|r| &r.material == m) && !self.packings.iter().any(|p| &p.material == m) {
                    return Err(c.fail(
                        &format!("{key}.material"),
                        format!(
                            "no region or packing is filled with material '{m}': the probe would have no particle to record"
                        ),
                    ));
                }
            }
            if let Some(a) = (0..dim).find(|&a| !inside(pr.at[a], a)) {
                return Err(c.fail(
                    &format!("{key}.at"),
                    format!(
                        "{} lies outside the domain [{}, {}] on axis {a}",
                        vec_text(&pr.at),
                        domain.min[a],
                        domain.max[a]
                    ),
                ));
            }
        }

        if let Some(d) = &self.decomposition {
            check_decomposition(d, &c)?;
        }

        // Packings.
        self.resolve_packings(&c, written)?;

        // Regions.
        if self.regions.is_empty() && self.imports.is_empty() && self.packings.is_empty() {
            return Err(c.fail(
                "regions",
                "at least one [[regions]], [[packings]] or [[imports]] entry is needed",
            ));
        }
        for (i, im) in self.imports.iter().enumerate() {
            if im.file.trim().is_empty() {
                return Err(c.fail(&format!("imports[{i}].file"), "empty: give the CSV file's path"));
            }
            if let Some(m) = &im.material
                && !self.materials.iter().any(|x| &x.name == m)
            {
                return Err(c.fail(&format!("imports[{i}].material"), format!("unknown material '{m}'")));
            }
        }
        let mut largest_spacing = (0.0, 0);
        for (i, r) in self.regions.iter_mut().enumerate() {
            let key = format!("regions[{i}]");
            if !self.materials.iter().any(|m| m.name == r.material) {
                let known: Vec<String> = self.materials.iter().map(|m| format!("'{}'", m.name)).collect();
                return Err(c.fail(
                    &format!("{key}.material"),
                    format!(
                        "unknown material '{}'; known materials: {}",
                        r.material,
                        known.join(", ")
                    ),
                ));
            }
            c.positive(&format!("{key}.spacing_scale"), r.spacing_scale)?;
            let spacing = self.lattice.spacing * r.spacing_scale;
            if spacing > largest_spacing.0 {
                largest_spacing = (spacing, i);
            }
            // fields given as expressions: compiled, and tried once at the shape's centre
            let field_rho = r.fields.as_ref().is_some_and(|f| f.rho.is_some());
            let field_energy = r.fields.as_ref().is_some_and(|f| f.p.is_some() || f.e.is_some());
            if let Some(f) = r.fields.as_mut() {
                let mut mid = [0.0; 3];
                for (a, m) in mid.iter_mut().enumerate().take(dim) {
                    let (lo, hi) = r.shape.bounds(a);
                    *m = 0.5 * (lo + hi);
                }
                if f.p.is_some() && f.e.is_some() {
                    return Err(c.fail(
                        &format!("{key}.fields.e"),
                        "give one of fields.p and fields.e, not both",
                    ));
                }
                for (name, field) in f.given_mut() {
                    let fk = format!("{key}.fields.{name}");
                    field.compile(&fk, &mid, |e, x| e.value(x).map(|_| ()), &c)?;
                    let axis = ["vx", "vy", "vz"].iter().position(|v| *v == name);
                    if axis.is_some_and(|a| a >= dim) {
                        return Err(c.fail(&fk, format!("there is no {name} in dimension {dim}")));
                    }
                }
                if r.vortex.is_some() || r.density_field.is_some() || r.velocity_field.is_some() {
                    return Err(c.fail(
                        &format!("{key}.fields"),
                        "give fields or one of vortex, density_field, velocity_field, not both",
                    ));
                }
            }
            if field_rho {
                if !r.rho.is_nan() {
                    return Err(c.fail(&format!("{key}.rho"), "give rho or fields.rho, not both"));
                }
            } else if r.rho.is_nan() && !written.contains(&format!("{key}.rho")) {
                return Err(c.src.error(
                    ErrorKind::MissingKey,
                    &format!("{key}.rho"),
                    "missing required key `rho` (the density, or fields.rho)",
                ));
            } else {
                c.positive(&format!("{key}.rho"), r.rho)?;
            }
            if field_energy {
                for (name, given) in [("p", r.p.is_some()), ("e", r.e.is_some())] {
                    if given {
                        return Err(c.fail(
                            &format!("{key}.{name}"),
                            "the state is given by fields.p or fields.e; remove the region's `p` and `e`",
                        ));
                    }
                }
            } else if r.vortex.is_some() {
                for (name, given) in [("p", r.p.is_some()), ("e", r.e.is_some())] {
                    if given {
                        return Err(c.fail(
                            &format!("{key}.{name}"),
                            "the pressure is set by the vortex; remove `p` and `e`",
                        ));
                    }
                }
            } else {
                c.p_or_e(&key, r.p, r.e)?;
                let ideal_gas = self
                    .materials
                    .iter()
                    .find(|m| m.name == r.material)
                    .is_some_and(|m| matches!(m.eos, EosSpec::IdealGas { .. }));
                for (name, value) in [("p", r.p), ("e", r.e)] {
                    if let Some(v) = value
                        && ideal_gas
                        && v < 0.0
                    {
                        return Err(c.fail(
                            &format!("{key}.{name}"),
                            format!(
                                "must be >= 0 for the ideal gas of material '{}' (p = (gamma - 1) rho e), got {v}",
                                r.material
                            ),
                        ));
                    }
                }
            }
            if r.velocity.is_empty() && !written.contains(&format!("{key}.velocity")) {
                r.velocity = vec![0.0; dim];
            } else {
                c.vector(&format!("{key}.velocity"), &r.velocity, dim)?;
            }
            let shape_key = format!("{key}.shape");
            check_shape(&mut r.shape, &shape_key, dim, &c)?;
            check_shape_resolution(&r.shape, &shape_key, spacing, dim, &c)?;
            let scale = (0..dim)
                .map(|a| domain.min[a].abs().max(domain.max[a].abs()).max(domain.length(a)))
                .fold(0.0, f64::max);
            if spacing < MIN_RELATIVE_SPACING * scale {
                let k = if r.spacing_scale == 1.0 {
                    "lattice.spacing".to_string()
                } else {
                    format!("{key}.spacing_scale")
                };
                return Err(c.fail(
                    &k,
                    format!(
                        "the spacing {spacing:e} of regions[{i}] is below {MIN_RELATIVE_SPACING:e} times the \
                         domain's coordinates ({scale:e}): neighbouring particles would not have distinct \
                         positions in double precision"
                    ),
                ));
            }
            if !field_rho && !(r.rho * spacing.powi(dim as i32)).is_normal() {
                return Err(c.fail(
                    &format!("{key}.rho"),
                    format!(
                        "a particle's mass rho * spacing^{dim} = {:e} is not a normal double (spacing \
                         {spacing:e}): scale the units",
                        r.rho * spacing.powi(dim as i32)
                    ),
                ));
            }
            if let Some(a) = (0..dim).find(|&a| {
                let (lo, hi) = r.shape.bounds(a);
                !(inside(lo, a) && inside(hi, a))
            }) {
                let (lo, hi) = r.shape.bounds(a);
                return Err(c.fail(
                    &shape_key,
                    format!(
                        "the shape spans [{lo}, {hi}] on axis {a}, outside the domain [{}, {}]",
                        domain.min[a], domain.max[a]
                    ),
                ));
            }
            if let Some(VelocityField::Radial { center, speed }) = &r.velocity_field {
                c.vector(&format!("{key}.velocity_field.center"), center, dim)?;
                c.finite(&format!("{key}.velocity_field.speed"), *speed)?;
            }
            if let Some(DensityField::Sine {
                amplitude,
                wavenumber,
                axis,
                phase,
            }) = &r.density_field
            {
                let fk = format!("{key}.density_field");
                c.finite(&format!("{fk}.amplitude"), *amplitude)?;
                c.finite(&format!("{fk}.wavenumber"), *wavenumber)?;
                c.finite(&format!("{fk}.phase"), *phase)?;
                if *axis >= dim {
                    return Err(c.fail(
                        &format!("{fk}.axis"),
                        format!("axis {axis} does not exist in dimension {dim}"),
                    ));
                }
                if amplitude.abs() >= r.rho {
                    return Err(c.fail(
                        &format!("{fk}.amplitude"),
                        format!(
                            "|amplitude| = {} must be less than rho = {}: the density would reach zero",
                            amplitude.abs(),
                            r.rho
                        ),
                    ));
                }
                if r.vortex.is_some() {
                    return Err(c.fail(
                        &fk,
                        "a vortex sets its own state: give `density_field` or `vortex`, not both",
                    ));
                }
            }
            if let Some(Vortex::Gresho { center }) = &r.vortex {
                if dim != 2 {
                    return Err(c.fail(
                        &format!("{key}.vortex"),
                        format!("the Gresho vortex is 2D; dimension = {dim}"),
                    ));
                }
                c.vector(&format!("{key}.vortex.center"), center, dim)?;
                if r.velocity_field.is_some() {
                    return Err(c.fail(
                        &format!("{key}.velocity_field"),
                        "give `velocity_field` or `vortex`, not both",
                    ));
                }
            }
        }
        for a in (0..dim).filter(|&a| domain.periodic[a]) {
            let (h, i) = largest_spacing;
            if domain.length(a) < 4.0 * h {
                return Err(c.fail(
                    "domain.periodic",
                    format!(
                        "periodic axis {a} has length {}, less than 4 x the particle spacing {h} of regions[{i}]",
                        domain.length(a)
                    ),
                ));
            }
        }

        // Energy injections.
        for (i, inj) in self.energy_injections.iter().enumerate() {
            let key = format!("energy_injections[{i}]");
            c.vector(&format!("{key}.center"), &inj.center, dim)?;
            if let Some(a) = (0..dim).find(|&a| !inside(inj.center[a], a)) {
                return Err(c.fail(
                    &format!("{key}.center"),
                    format!("{} lies outside the domain on axis {a}", vec_text(&inj.center)),
                ));
            }
            c.positive(&format!("{key}.energy"), inj.energy)?;
            c.non_negative(&format!("{key}.radius"), inj.radius)?;
        }

        // Output.
        c.non_negative("output.snapshot_every", self.output.snapshot_every)?;
        let every = self.output.snapshot_every;
        if every > 0.0 && self.t_end / every > MAX_SNAPSHOTS as f64 {
            return Err(c.fail(
                "output.snapshot_every",
                format!(
                    "{every:e} gives t_end / snapshot_every = {:.3e} snapshots, more than the limit of \
                     {MAX_SNAPSHOTS}; give at least t_end / {MAX_SNAPSHOTS} = {:e} (or 0: none)",
                    self.t_end / every,
                    self.t_end / MAX_SNAPSHOTS as f64
                ),
            ));
        }
        c.positive("output.max_energy_drift", self.output.max_energy_drift)?;
        if self.output.fragment_min_particles == 0 {
            return Err(c.fail(
                "output.fragment_min_particles",
                "0: give at least 1 (bodies of at least this many particles are counted)",
            ));
        }

        // Exact solution.
        if let Some(exact) = &self.exact {
            check_exact(exact, dim, &c)?;
            if matches!(exact, Exact::PlateImpact { .. }) && self.materials.iter().all(|m| m.strength.is_none()) {
                return Err(c.fail(
                    "exact.kind",
                    "plate_impact compares the longitudinal stress of a solid: it needs a material with a \
                     strength law",
                ));
            }
            crate::validate::check_solution(exact, dim, self.t_end).map_err(|e| {
                c.fail(
                    "exact",
                    format!("the exact solution cannot be computed from these parameters: {e:#}"),
                )
            })?;
            if let Some(g) = exact.gamma() {
                let gases: Vec<(&str, f64)> = self
                    .materials
                    .iter()
                    .filter_map(|m| match m.eos {
                        EosSpec::IdealGas { gamma } => Some((m.name.as_str(), gamma)),
                        _ => None,
                    })
                    .collect();
                if let Some((name, mg)) = gases.first()
                    && !gases.iter().any(|(_, mg)| (mg - g).abs() <= 1e-12 * g.abs())
                {
                    return Err(c.fail(
                        "exact.gamma",
                        format!(
                            "{g} differs from the ideal-gas gamma {mg} of material '{name}': the reference \
                             would describe another gas than the one simulated"
                        ),
                    ));
                }
            }
        }
        Ok(())
    }

    fn resolve_method(&mut self, c: &Checks<'_>, written: &SourceMap) -> Result<(), SceneError> {
        let m = &mut self.method;
        c.positive("method.eta", m.eta)?;
        if !(m.cfl.is_finite() && m.cfl > 0.0 && m.cfl <= 1.0) {
            return Err(c.fail("method.cfl", format!("must be in (0, 1], got {}", m.cfl)));
        }
        c.non_negative("method.skin", m.skin)?;
        c.non_negative("method.conduction", m.conduction)?;
        let (scheme, other) = match m.scheme {
            SchemeKind::Csph => ("csph", "sph"),
            SchemeKind::Sph => ("sph", "csph"),
        };
        for name in m.unused_keys() {
            let key = format!("method.{name}");
            if written.contains(&key) {
                return Err(c.fail(
                    &key,
                    format!("only used by scheme = \"{other}\" (the scheme is \"{scheme}\"); remove it"),
                ));
            }
        }
        if !matches!(m.order, 1 | 2) {
            return Err(c.fail("method.order", format!("must be 1 or 2, got {}", m.order)));
        }
        c.non_negative("method.av_alpha", m.av_alpha)?;
        c.non_negative("method.artificial_stress", m.artificial_stress)?;
        c.non_negative("method.hourglass_stiffness", m.hourglass_stiffness)?;
        if !(m.stretch_h_cap.is_finite() && m.stretch_h_cap >= 1.0) {
            return Err(c.fail(
                "method.stretch_h_cap",
                format!("must be finite and >= 1 (1 = off), got {}", m.stretch_h_cap),
            ));
        }
        if m.stretch_kernel == StretchKernel::Anisotropic && m.stretch_h_cap <= 1.0 {
            return Err(c.fail(
                "method.stretch_kernel",
                "\"anisotropic\" needs method.stretch_h_cap > 1 (the kernel's largest stretch factor)".to_string(),
            ));
        }
        c.non_negative("method.av_beta", m.av_beta)
    }
}

fn check_exact(exact: &Exact, dim: usize, c: &Checks<'_>) -> Result<(), SceneError> {
    let gamma_ok = |g: f64| {
        if g.is_finite() && g > 1.0 {
            Ok(())
        } else {
            Err(c.fail("exact.gamma", format!("must be > 1, got {g}")))
        }
    };
    c.window("exact.window", exact.window())?;
    match exact {
        Exact::Riemann {
            gamma, left, right, x0, ..
        } => {
            gamma_ok(*gamma)?;
            for (side, s) in [("left", left), ("right", right)] {
                c.positive(&format!("exact.{side}.rho"), s.rho)?;
                c.finite(&format!("exact.{side}.u"), s.u)?;
                c.non_negative(&format!("exact.{side}.p"), s.p)?;
            }
            c.finite("exact.x0", *x0)
        }
        Exact::Sedov {
            gamma,
            energy,
            rho0,
            center,
            ..
        } => {
            gamma_ok(*gamma)?;
            c.positive("exact.energy", *energy)?;
            c.positive("exact.rho0", *rho0)?;
            c.vector("exact.center", center, dim)
        }
        Exact::Noh {
            gamma,
            rho0,
            speed,
            center,
            ..
        } => {
            gamma_ok(*gamma)?;
            c.positive("exact.rho0", *rho0)?;
            c.finite("exact.speed", *speed)?;
            c.vector("exact.center", center, dim)
        }
        Exact::Gresho { center, .. } => c.vector("exact.center", center, dim),
        Exact::Hugoniot { rho0, c0, s, up, .. } => {
            c.positive("exact.rho0", *rho0)?;
            c.positive("exact.c0", *c0)?;
            c.non_negative("exact.s", *s)?;
            c.positive("exact.up", *up)
        }
        Exact::PlateImpact {
            rho0,
            c0,
            s,
            gamma0,
            shear_modulus,
            yield_stress,
            impact_speed,
            ..
        } => {
            if dim != 1 {
                return Err(c.fail("exact.kind", "plate_impact is a 1D (uniaxial strain) solution"));
            }
            c.positive("exact.rho0", *rho0)?;
            c.positive("exact.c0", *c0)?;
            c.non_negative("exact.s", *s)?;
            c.non_negative("exact.gamma0", *gamma0)?;
            c.positive("exact.shear_modulus", *shear_modulus)?;
            c.positive("exact.yield_stress", *yield_stress)?;
            c.positive("exact.impact_speed", *impact_speed)
        }
    }
}
