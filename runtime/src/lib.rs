//! # csph-runtime
//!
//! The actor-per-Voronoi-cell runtime (VD3: Zhakhovskii et al., CCGrid 2005; Dyachkov et al.,
//! Lobachevskii J. Math. 38 (2017) 893). The domain is split into Voronoi cells around
//! generators; every cell is an actor (a task on a multi-thread tokio executor with
//! `threads` workers) that owns its particles and a physics [`Stepper`], held as a
//! [`BoxedStepper`] so that the runtime is compiled once per dimension whatever the scene's
//! kernel and pair scheme (the pair loops inside stay monomorphised). Cells exchange
//! halos with their neighbours and compute their own pairs while the halos are in flight;
//! a coordinator actor reduces the time step, decides collective pair-list rebuilds,
//! measures each cell's load `L = t_compute / t_total` and moves the generators
//! (`Δr_i = (1 − σ) Δr_mc,i + σ Σ_j Δg_ij`); a writer actor (an OS thread) writes output and
//! checkpoints off the compute path. Every message is one [`message::Message`] enum, carried
//! by a [`transport::Transport`].
//!
//! * [`config`] — decomposition parameters and their validation;
//! * [`geometry`] — generators, assignment, links, halo bands, balancing shifts;
//! * [`coordinator`] — the coordinator actor: time step, rebuild schedule, balancing windows,
//!   re-placement of cells on ranks;
//! * [`message`] — the message vocabulary and its payloads; [`report`] — load rows and step
//!   numbers; [`transport`] — the transport interface;
//! * [`output`] — writer, checkpoints, Chrome trace, load table;
//! * [`error`] — typed errors: a cell's failed step, the writer's, a checkpoint's, MPI's;
//! * [`cell`] — the cell actor, one module per phase of its step; [`tree`] — the combining
//!   tree of commands and reports;
//! * [`placement`] — cells on ranks by generator position; [`probe`] — probe records;
//! * [`timeline`] — the time-step rules (end time, snapshot times, collapse) both drivers
//!   follow;
//! * [`emulate`] — many ranks in one process: LogGP network model and virtual clocks;
//! * `mpi` (feature `mpi`) — cells on MPI ranks.
//!
//! [`run`] runs every cell in this process; [`run_distributed`] runs the cells of this rank
//! of an MPI job, or every cell on emulated ranks ([`Distribution`]).
#![warn(missing_docs)]

pub mod cell;
pub mod checkpoint;
pub mod config;
pub mod coordinator;
pub mod emulate;
pub mod error;
pub mod geometry;
pub mod launcher;
pub mod message;
#[cfg(feature = "mpi")]
pub mod mpi;
pub mod output;
pub mod placement;
pub mod probe;
pub mod report;
pub mod stop;
pub mod timeline;
pub mod transport;
pub mod tree;

use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use csph_physics::boundary::Domain;
use csph_physics::cell_stepper::BoxedStepper;
use csph_physics::diagnostics::Totals;
use csph_physics::kernel::Kernel;
use csph_physics::scheme::PairScheme;
use csph_physics::stepper::Stepper;
use csph_physics::store::Particles;
use csph_physics::{PhysicsError, Vector};
use thiserror::Error;

pub use checkpoint::{Checkpoint, CheckpointDriver, CheckpointFile, CheckpointHeader};
pub use config::{
    BalanceLoad, BalanceMethod, ConfigError, DecompositionConfig, ExchangeStrategy, LateRebuild, MAX_THREADS, Mode,
    Placement, ReplaceWeight,
};
pub use coordinator::{CoordinatorState, LoadRow, StepStat};
pub use error::{CheckpointError, CoordinatorError, FailureKind, MpiError, StepFailure, WriterError};
pub use output::{MergedFrame, NoOutput, OutputSink, SinkError};

use crate::coordinator::Coordinator;
use crate::emulate::{Clocks, Emulation, EmulationReport};
use crate::message::{CellLists, Message, ParticleBatch, TraceEvent};
use crate::transport::{EmulatedTransport, LocalReceiver, LocalTransport, Receiver, Transport};

/// Version of the message vocabulary and checkpoint format (bumped when they change; 5: the
/// particle and halo columns travel as byte strings, [`csph_physics::columns`]; 8: the
/// coordinator state keeps the window's exchange times, for the `busy` load; 9: a checkpoint
/// stores the fingerprint of the scene it belongs to, [`Checkpoint::scene`]; 10: any driver
/// writes one, [`Checkpoint::driver`], with the single-cell stepper's state and the step
/// history; 12: CRC-32s of a checkpoint's head and blocks, and the emulation so far in the
/// coordinator state; 13: halos carry the specific internal energy, for CSPH's pair
/// conduction).
pub const PROTOCOL_VERSION: u32 = 13;

/// A failed parallel run.
#[derive(Debug, Error)]
pub enum RuntimeError {
    /// Bad decomposition parameters.
    #[error(transparent)]
    Config(#[from] ConfigError),
    /// The coordinator stopped the run: the failing cell's [`StepFailure`] (it names the
    /// step, cell and particle) as relayed, or the coordinator's own failure (a time step
    /// that collapsed, a message it could not send).
    #[error("{0}")]
    Coordinator(CoordinatorError),
    /// A cell of this process failed (on a rank without the coordinator: the cause of the
    /// failure, rather than a cell stopped because of one elsewhere).
    #[error("{0}")]
    Step(StepFailure),
    /// Setting up a cell's stepper failed.
    #[error("cell {cell}: {source}")]
    Setup {
        /// Cell.
        cell: usize,
        /// Cause.
        source: PhysicsError,
    },
    /// The executor, a transport or the writer failed.
    #[error("runtime: {0}")]
    Internal(String),
    /// Output or checkpoint writing failed.
    #[error("output: {0}")]
    Output(WriterError),
    /// Cells cannot be placed on the ranks.
    #[error("placement: {0}")]
    Placement(String),
    /// The MPI layer failed (or the ranks disagree).
    #[error("MPI: {0}")]
    Mpi(MpiError),
    /// A checkpoint to start from cannot be read.
    #[error("{0}")]
    Checkpoint(CheckpointError),
}

impl RuntimeError {
    /// True for a cell stopped because of a failure elsewhere ([`StepFailure::is_consequence`]):
    /// not the root cause of a failed run.
    pub fn is_consequence(&self) -> bool {
        matches!(self, RuntimeError::Step(f) if f.is_consequence())
    }
}

/// What to run.
#[derive(Clone, Debug)]
pub struct RunSpec<const D: usize> {
    /// Decomposition parameters.
    pub config: DecompositionConfig,
    /// Simulation box and periodic axes.
    pub domain: Domain<D>,
    /// End time.
    pub t_end: f64,
    /// Snapshot interval (≤ 0: none).
    pub snapshot_every: f64,
    /// Test transport: hold every halo/migration message back this long.
    pub halo_delay: Option<Duration>,
    /// Where checkpoints go (written atomically), when `config.checkpoint_every > 0`.
    pub checkpoint_path: Option<PathBuf>,
    /// Probes ([`probe`]): their records reach the sink's [`OutputSink::probe_row`].
    pub probes: Vec<probe::ProbeSpec<D>>,
    /// When to stop early with a checkpoint ([`stop`]); the checkpoint goes to
    /// `checkpoint_path`.
    pub stop: Option<stop::StopRule>,
}

/// Where a run starts.
#[allow(clippy::large_enum_variant)] // built once per run
pub enum Start<const D: usize> {
    /// From particles in box coordinates (state phase not needed).
    Fresh(Particles<D>),
    /// From a checkpoint, on its decomposition (its cells, generators and store orders):
    /// bitwise the run that wrote it. Each MPI rank reads its own cells' particles.
    Resume(Box<CheckpointFile<D>>),
    /// From a checkpoint of any decomposition (or of the single-cell driver), on this run's:
    /// the particles are decomposed afresh (each cell's ordered by id, whatever the
    /// decomposition that wrote them), the run state carries over
    /// ([`CoordinatorState::continued`]). The checkpoint is streamed one cell at a time and
    /// each MPI rank keeps the particles of its own new cells.
    Continue(Box<CheckpointFile<D>>),
}

/// Median and maximum of latency samples, seconds.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Latency {
    /// Samples.
    pub count: usize,
    /// Median.
    pub median_s: f64,
    /// 99th percentile.
    pub p99_s: f64,
    /// Maximum.
    pub max_s: f64,
}

impl Latency {
    fn of(mut v: Vec<f64>) -> Self {
        if v.is_empty() {
            return Latency::default();
        }
        v.sort_by(f64::total_cmp);
        let q = |f: f64| v[((v.len() - 1) as f64 * f).round() as usize];
        Latency {
            count: v.len(),
            median_s: q(0.5),
            p99_s: q(0.99),
            max_s: v[v.len() - 1],
        }
    }
}

/// A finished parallel run.
pub struct RunResult<const D: usize> {
    /// Final particles (ordered by id, wrapped into the box) and their cells.
    pub final_state: MergedFrame<D>,
    /// Steps taken.
    pub steps: u64,
    /// Final time.
    pub time: f64,
    /// Wall seconds of the stepping.
    pub wall_s: f64,
    /// Collective rebuild steps.
    pub rebuilds: u64,
    /// Steps redone as rebuild steps (pipelined time step: the look-ahead missed a rebuild).
    pub redos: u64,
    /// Rebuild rounds that needed the separate halo-band round (no band hint, or one short).
    pub band_rounds: u64,
    /// Of the rebuilds, those taken at the end of a step (`decomposition.late_rebuild`).
    pub late_rebuilds: u64,
    /// Totals at the start and at the end (reduced in cell order).
    pub start_totals: Option<Totals<D>>,
    /// Totals at the end.
    pub end_totals: Option<Totals<D>>,
    /// Load per balancing window.
    pub load_rows: Vec<LoadRow>,
    /// Per-step timings.
    pub step_stats: Vec<StepStat>,
    /// Per-cell timelines.
    pub traces: Vec<Vec<TraceEvent>>,
    /// Scheduling delay of a probe: every millisecond a trivial task is spawned and the time
    /// until a worker runs it is recorded (how much the compute actors starve the executor).
    pub probe_delay: Latency,
    /// Coordinator → cell command latency.
    pub command_latency: Latency,
    /// Final generators.
    pub generators: Vec<Vector<D>>,
    /// Rank of every cell (all 0 in one process).
    pub rank_of: Vec<usize>,
    /// Virtual-time figures of an emulated run.
    pub emulation: Option<EmulationReport>,
    /// Why the run stopped before its end with a checkpoint (`None`: it reached its end).
    pub interrupted: Option<stop::Interrupt>,
    /// The run's communication-overlap books, over every cell and step.
    pub overlap: report::OverlapBooks,
}

/// Where the cells run.
#[derive(Clone, Debug, Default)]
pub enum Distribution {
    /// Every cell in this process, wall-clock timings.
    #[default]
    Local,
    /// Every cell in this process, placed on emulated ranks that exchange messages over a
    /// modelled network; timings in virtual seconds.
    Emulated(Emulation),
    /// This process is one rank of an MPI job: it runs the cells placed on it (the
    /// coordinator and the writer run on rank 0).
    #[cfg(feature = "mpi")]
    Mpi(&'static mpi::MpiWorld),
}

impl Distribution {
    /// The MPI job this process belongs to, when there is one with more than one rank;
    /// `Local` otherwise.
    pub fn from_environment() -> Self {
        #[cfg(feature = "mpi")]
        if let Some(w) = mpi::world()
            && w.size() > 1
        {
            return Distribution::Mpi(w);
        }
        Distribution::Local
    }

    /// True for an MPI job.
    pub fn is_mpi(&self) -> bool {
        match self {
            #[cfg(feature = "mpi")]
            Distribution::Mpi(_) => true,
            _ => false,
        }
    }

    /// Ranks of the distribution (MPI ranks, emulated ranks; 1 in one process).
    pub fn ranks(&self) -> usize {
        match self {
            #[cfg(feature = "mpi")]
            Distribution::Mpi(w) => w.size(),
            Distribution::Emulated(e) => e.ranks,
            Distribution::Local => 1,
        }
    }

    /// This process's rank (0 unless MPI).
    pub fn rank(&self) -> usize {
        match self {
            #[cfg(feature = "mpi")]
            Distribution::Mpi(w) => w.rank(),
            _ => 0,
        }
    }
}

/// FNV-1a over 64-bit words.
#[cfg(feature = "mpi")]
struct Fingerprint(u64);

#[cfg(feature = "mpi")]
impl Fingerprint {
    fn new() -> Self {
        Fingerprint(0xcbf2_9ce4_8422_2325)
    }
    fn word(&mut self, w: u64) {
        for b in w.to_le_bytes() {
            self.0 ^= b as u64;
            self.0 = self.0.wrapping_mul(0x0000_0100_0000_01b3);
        }
    }
    fn f(&mut self, x: f64) {
        self.word(x.to_bits());
    }
}

/// Runs a decomposed simulation with every cell in this process. `make_stepper` builds one
/// cell's stepper (same models, walls and domain as the single-cell driver would use; the
/// runtime turns off its periodic self-images). `sink` receives the snapshots on the writer
/// thread.
pub fn run<const D: usize, K, S, F>(
    spec: &RunSpec<D>,
    start: Start<D>,
    make_stepper: F,
    sink: Box<dyn OutputSink<D>>,
) -> Result<RunResult<D>, RuntimeError>
where
    K: Kernel + Send + 'static,
    S: PairScheme<D> + Send + 'static,
    F: Fn() -> Result<Stepper<D, K, S>, PhysicsError>,
{
    run_distributed(spec, start, make_stepper, sink, &Distribution::Local, 0)?
        .ok_or_else(|| RuntimeError::Internal("no coordinator in this process".into()))
}

/// Runs a decomposed simulation on `distribution`: cells are placed on ranks by generator
/// position ([`placement::place_cells`], weighted by particles). Returns the result on the
/// rank that holds the coordinator (rank 0), `None` on the others. Under MPI every rank must
/// be given the same `start` and `spec`; a fingerprint of them (and of `scene_fingerprint`)
/// is compared across ranks first, and a mismatch is the same error on every rank. Every
/// checkpoint the run writes stores `scene_fingerprint` ([`Checkpoint::scene`]), so that a
/// resume can tell whether a checkpoint and a scene belong together.
pub fn run_distributed<const D: usize, K, S, F>(
    spec: &RunSpec<D>,
    start: Start<D>,
    make_stepper: F,
    sink: Box<dyn OutputSink<D>>,
    distribution: &Distribution,
    scene_fingerprint: u64,
) -> Result<Option<RunResult<D>>, RuntimeError>
where
    K: Kernel + Send + 'static,
    S: PairScheme<D> + Send + 'static,
    F: Fn() -> Result<Stepper<D, K, S>, PhysicsError>,
{
    // the cells hold their steppers behind `CellStepper`: the runtime below is compiled once
    // per dimension, not once per model set
    let boxed = || make_stepper().map(|st| Box::new(st) as BoxedStepper<D>);
    run_distributed_boxed(
        spec,
        start,
        &boxed,
        S::NEEDS_GRADIENTS,
        sink,
        distribution,
        scene_fingerprint,
    )
}

/// [`run_distributed`] on a factory of boxed steppers, whatever their model set (`grads`:
/// the scheme needs the gradient fields). A caller that dispatches on the scene's models
/// calls this from its generic code, and keeps the rest of its own driver generic only over
/// the dimension.
pub fn run_distributed_boxed<const D: usize>(
    spec: &RunSpec<D>,
    start: Start<D>,
    make_stepper: &dyn Fn() -> Result<BoxedStepper<D>, PhysicsError>,
    grads: bool,
    sink: Box<dyn OutputSink<D>>,
    distribution: &Distribution,
    scene_fingerprint: u64,
) -> Result<Option<RunResult<D>>, RuntimeError> {
    let cfg = &spec.config;
    let domain = spec.domain;
    let n = cfg.cells;
    // cells' particles and the coordinator's starting state
    let ranks = distribution.ranks();
    // (no cells at all: the configuration's own error below)
    if n > 0 && (ranks == 0 || ranks > n) {
        return Err(RuntimeError::Placement(format!(
            "{ranks} ranks for {n} cells: every rank needs at least one cell (give --cells ≥ ranks)"
        )));
    }
    // under MPI a rank reads from a checkpoint only the particles of its own cells
    let here = distribution.is_mpi().then(|| distribution.rank());
    let mine = |rank_of: &[usize], c: usize| here.is_none_or(|r| rank_of[c] == r);
    // cells' particles, the coordinator's starting state and the cells' placement weights
    // (and, resuming on the same cells, their lists: no rebuild at the checkpoint)
    type Started<const D: usize> = (
        Vec<Particles<D>>,
        Vec<Option<CellLists<D>>>,
        CoordinatorState<D>,
        Vec<f64>,
        bool,
    );
    let (cell_parts, cell_lists, state, weights, fresh): Started<D> = match start {
        Start::Fresh(all) => {
            cfg.validate(all.len())?;
            let (parts, gens) = decompose(all, cfg, &domain, grads);
            let weights = parts.iter().map(|p| p.len() as f64 + 1.0).collect();
            let none = vec![None; parts.len()];
            (parts, none, CoordinatorState::new(gens), weights, true)
        }
        Start::Continue(f) => {
            let (parts, gens, weights) = continue_decomposed(&f, cfg, &domain, grads, ranks, here)?;
            let none = vec![None; parts.len()];
            (parts, none, f.meta.state.continued(gens), weights, false)
        }
        Start::Resume(f) => {
            if f.cells() != n {
                return Err(RuntimeError::Placement(format!(
                    "the checkpoint holds {} cells, the run has {n}: resume it on its own cells, or let it \
                     decompose afresh",
                    f.cells()
                )));
            }
            let weights: Vec<f64> = f.counts().iter().map(|&k| k as f64 + 1.0).collect();
            let rank_of = placement::place_cells(&f.meta.state.generators, &weights, ranks);
            let parts = (0..n)
                .map(|c| match mine(&rank_of, c) {
                    true => f.cell(c).map(|b| b.to_particles(grads)),
                    false => Ok(Particles::new(grads)),
                })
                .collect::<Result<Vec<_>, _>>()
                .map_err(RuntimeError::Checkpoint)?;
            let lists = (0..n)
                .map(|c| match mine(&rank_of, c) {
                    true => f.cell_lists(c),
                    false => Ok(None),
                })
                .collect::<Result<Vec<_>, _>>()
                .map_err(RuntimeError::Checkpoint)?;
            let mut state = f.meta.state.clone();
            // a checkpoint without every cell's lists resumes with a rebuild (the index in the
            // head says, the same on every rank)
            if f.meta.blocks.iter().any(|b| b.list_bytes == 0)
                && let Some(next) = state.next.as_mut()
                && !next.rebuild
            {
                next.rebuild = true;
                next.late = false;
                next.generators = Some(state.generators.clone());
                next.frame_velocity = state.frame_velocity;
            }
            (parts, lists, state, weights, false)
        }
    };
    #[cfg(not(feature = "mpi"))]
    let _ = fresh;
    if let (false, Some(r)) = (fresh, here) {
        let held: usize = cell_parts.iter().map(|p| p.len()).sum();
        let total: f64 = weights.iter().map(|w| w - 1.0).sum();
        let cells = cell_parts.iter().filter(|p| !p.is_empty()).count();
        tracing::info!(
            rank = r,
            "read from the checkpoint: {held} of {total} particles, {cells} of {n} cells"
        );
    }
    #[cfg(feature = "mpi")]
    if let Distribution::Mpi(w) = distribution {
        let mut fp = Fingerprint::new();
        fp.word(scene_fingerprint);
        fp.word(n as u64);
        fp.f(spec.t_end);
        fp.f(spec.snapshot_every);
        for g in &state.generators {
            g.iter().for_each(|&x| fp.f(x));
        }
        weights.iter().for_each(|&w| fp.f(w));
        fp.f(state.t);
        fp.word(state.step);
        // a fresh start's particles are the same on every rank; a resumed rank holds its own
        for p in cell_parts.iter().filter(|_| fresh) {
            fp.word(p.len() as u64);
            p.id.iter().for_each(|&i| fp.word(i));
            p.x.iter().for_each(|x| x.iter().for_each(|&c| fp.f(c)));
            p.v.iter().for_each(|x| x.iter().for_each(|&c| fp.f(c)));
            for k in 0..p.len() {
                fp.f(p.m[k]);
                fp.f(p.rho[k]);
                fp.f(p.e[k]);
                fp.f(p.h[k]);
                fp.word(p.material[k] as u64);
            }
        }
        w.check_same(fp.0, "the scene (particles, generators, end time)")
            .map_err(RuntimeError::Mpi)?;
    }
    let mut rank_of = placement::place_cells(&state.generators, &weights, ranks);
    rank_of.extend([0, 0]); // coordinator and writer on rank 0
    let n_ep = n + 2;
    match distribution {
        Distribution::Local => {
            let (transport, rxs) = match spec.halo_delay {
                Some(d) => LocalTransport::<D>::with_halo_delay(n_ep, d),
                None => LocalTransport::<D>::new(n_ep),
            };
            let rxs = rxs.into_iter().map(Some).collect();
            launch(
                spec,
                cell_parts,
                cell_lists,
                state,
                make_stepper,
                sink,
                transport,
                rxs,
                rank_of,
                None,
                None,
                scene_fingerprint,
            )
        }
        Distribution::Emulated(e) => {
            let clocks = Arc::new(Clocks::new(e.network.clone(), rank_of[..n].to_vec(), ranks));
            if let Some(before) = &state.emulation {
                clocks.continue_from(before);
            }
            let (transport, rxs) = EmulatedTransport::<D>::new(n_ep, clocks.clone());
            let rxs = rxs.into_iter().map(Some).collect();
            launch(
                spec,
                cell_parts,
                cell_lists,
                state,
                make_stepper,
                sink,
                transport,
                rxs,
                rank_of,
                Some(clocks),
                None,
                scene_fingerprint,
            )
        }
        #[cfg(feature = "mpi")]
        Distribution::Mpi(w) => {
            let (transport, ends) = mpi::MpiTransport::<D>::new(w, rank_of.clone()).map_err(RuntimeError::Mpi)?;
            let me = w.rank();
            let mut rxs = Vec::with_capacity(n_ep);
            let mut parked = Vec::with_capacity(n);
            for (e, rx) in ends.receivers.into_iter().enumerate() {
                let here = rank_of[e] == me;
                if e >= n {
                    rxs.push(here.then_some(rx));
                } else if here {
                    rxs.push(Some(rx));
                    parked.push(None);
                } else {
                    // waits in the pool for the cell to move here
                    rxs.push(None);
                    parked.push(Some(rx));
                }
            }
            let res = launch(
                spec,
                cell_parts,
                cell_lists,
                state,
                make_stepper,
                sink,
                transport,
                rxs,
                rank_of,
                None,
                Some(Host { rx: ends.host, parked }),
                scene_fingerprint,
            );
            // every rank waits for the others before it reports (the writer on rank 0 has
            // every frame by now); on an error this is where the other ranks are waited for
            let fin = w.finish(Duration::from_secs(120)).map_err(RuntimeError::Mpi);
            mpi::MpiTransport::<D>::detach(w);
            match (res, fin) {
                (Err(e), _) => Err(e),
                (Ok(_), Err(e)) => Err(e),
                (Ok(r), Ok(())) => Ok(r),
            }
        }
    }
}

/// The generators `cfg.placement` puts on particles spanning `lo..hi` (a periodic axis, and
/// every axis of the `domain` placement, spans the whole box); the `counts` placement needs
/// the particles' positions `x` (in id order, for the same result from any store order).
fn place_generators<const D: usize>(
    cfg: &DecompositionConfig,
    domain: &Domain<D>,
    mut lo: Vector<D>,
    mut hi: Vector<D>,
    x: Option<&[Vector<D>]>,
) -> Vec<Vector<D>> {
    for a in 0..D {
        if domain.periodic[a] || cfg.placement == Placement::Domain {
            lo[a] = domain.min[a];
            hi[a] = domain.max[a];
        }
    }
    match (cfg.placement, x) {
        (Placement::Counts, Some(x)) => geometry::count_balanced_generators(x, cfg.cells),
        (p, _) => geometry::initial_generators(p, cfg.cells, &lo, &hi),
    }
}

/// The cells' particles and generators of a run that starts from the particles `all` (box
/// coordinates), placed by `cfg.placement` and assigned to the nearest generator.
fn decompose<const D: usize>(
    mut all: Particles<D>,
    cfg: &DecompositionConfig,
    domain: &Domain<D>,
    grads: bool,
) -> (Vec<Particles<D>>, Vec<Vector<D>>) {
    let n = cfg.cells;
    for x in all.x.iter_mut() {
        domain.wrap(x);
    }
    let mut lo = Vector::<D>::repeat(f64::INFINITY);
    let mut hi = Vector::<D>::repeat(f64::NEG_INFINITY);
    for x in &all.x {
        lo = lo.inf(x);
        hi = hi.sup(x);
    }
    let gens = place_generators(cfg, domain, lo, hi, Some(&all.x));
    let assign = geometry::assign_initial(&all.x, &gens, domain);
    let grad = all.grad.is_some() || grads;
    let mut batches: Vec<ParticleBatch<D>> = vec![ParticleBatch::default(); n];
    for (i, (c, x)) in assign.iter().enumerate() {
        let b = &mut batches[*c];
        b.push_from(&all, i, &Vector::zeros(), None);
        let last = b.len() - 1;
        b.x[last] = *x;
    }
    let parts = batches.iter().map(|b| b.to_particles(grad)).collect();
    (parts, gens)
}

/// The cells' particles, their generators and their placement weights.
type Decomposed<const D: usize> = (Vec<Particles<D>>, Vec<Vector<D>>, Vec<f64>);

/// [`decompose`] from a checkpoint file, one cell's block at a time: the generators of a
/// fresh start on the checkpoint's particles, each particle assigned to the nearest one, the
/// cells' particles ordered by id. Under MPI (`here`: this rank) only the cells placed on
/// this rank (of the placement on `ranks`) are kept and the blocks are read twice (counts
/// for the placement, then the particles); in one process every cell is kept, in one pass.
fn continue_decomposed<const D: usize>(
    f: &CheckpointFile<D>,
    cfg: &DecompositionConfig,
    domain: &Domain<D>,
    grads: bool,
    ranks: usize,
    here: Option<usize>,
) -> Result<Decomposed<D>, RuntimeError> {
    let n = cfg.cells;
    cfg.validate(f.counts().iter().sum())?;
    let block = |c: usize| -> Result<(Particles<D>, Vec<Vector<D>>), RuntimeError> {
        let p = f.cell(c).map_err(RuntimeError::Checkpoint)?.to_particles(false);
        let x =
            p.x.iter()
                .map(|x| {
                    let mut y = *x;
                    domain.wrap(&mut y);
                    y
                })
                .collect();
        Ok((p, x))
    };
    let gens = if cfg.placement == Placement::Counts {
        let mut pos: Vec<(u64, Vector<D>)> = Vec::new();
        for c in 0..f.cells() {
            let (p, x) = block(c)?;
            pos.extend(p.id.iter().copied().zip(x));
        }
        pos.sort_unstable_by_key(|e| e.0);
        let x: Vec<Vector<D>> = pos.into_iter().map(|e| e.1).collect();
        place_generators(cfg, domain, Vector::zeros(), Vector::zeros(), Some(&x))
    } else {
        let mut lo = Vector::<D>::repeat(f64::INFINITY);
        let mut hi = Vector::<D>::repeat(f64::NEG_INFINITY);
        for b in f.meta.blocks.iter().filter(|b| b.particles > 0) {
            lo = lo.inf(&b.lo);
            hi = hi.sup(&b.hi);
        }
        place_generators(cfg, domain, lo, hi, None)
    };
    let mut batches: Vec<ParticleBatch<D>> = vec![ParticleBatch::default(); n];
    let mut counts = vec![0usize; n];
    let everything = here.is_none();
    if !everything {
        for c in 0..f.cells() {
            let (_, x) = block(c)?;
            for (cell, _) in geometry::assign_initial(&x, &gens, domain) {
                counts[cell] += 1;
            }
        }
    }
    let keep: Vec<bool> = if everything {
        vec![true; n]
    } else {
        let weights: Vec<f64> = counts.iter().map(|&k| k as f64 + 1.0).collect();
        let rank_of = placement::place_cells(&gens, &weights, ranks);
        (0..n).map(|c| Some(rank_of[c]) == here).collect()
    };
    for c in 0..f.cells() {
        let (p, x) = block(c)?;
        for (i, (cell, xc)) in geometry::assign_initial(&x, &gens, domain).into_iter().enumerate() {
            if everything {
                counts[cell] += 1;
            }
            if keep[cell] {
                let b = &mut batches[cell];
                b.push_from(&p, i, &Vector::zeros(), None);
                let last = b.len() - 1;
                b.x[last] = xc;
            }
        }
    }
    let parts = batches
        .iter()
        .map(|b| crate::checkpoint::by_id(b).to_particles(grads))
        .collect();
    let weights = counts.iter().map(|&k| k as f64 + 1.0).collect();
    Ok((parts, gens, weights))
}

/// The host of a rank (MPI): the channel on which cells that move here arrive, and the
/// receivers of the cells that are elsewhere now.
#[cfg_attr(not(feature = "mpi"), allow(dead_code))]
struct Host<const D: usize> {
    rx: LocalReceiver<D>,
    parked: Vec<Option<LocalReceiver<D>>>,
}

/// Starts this process's actors on `transport` (`rxs[e]` is `None` for the endpoints of other
/// ranks) and waits for them; with a `host` (MPI) also the actors of the cells that move here.
#[allow(clippy::too_many_arguments)]
fn launch<const D: usize, T>(
    spec: &RunSpec<D>,
    cell_parts: Vec<Particles<D>>,
    cell_lists: Vec<Option<CellLists<D>>>,
    state: CoordinatorState<D>,
    make_stepper: &dyn Fn() -> Result<BoxedStepper<D>, PhysicsError>,
    sink: Box<dyn OutputSink<D>>,
    transport: Arc<T>,
    mut rxs: Vec<Option<LocalReceiver<D>>>,
    rank_of: Vec<usize>,
    clocks: Option<Arc<Clocks>>,
    host: Option<Host<D>>,
    scene_fingerprint: u64,
) -> Result<Option<RunResult<D>>, RuntimeError>
where
    T: Transport<D, Rx = LocalReceiver<D>>,
{
    let cfg = &spec.config;
    let domain = spec.domain;
    let n = cfg.cells;
    let writer_rx = rxs.pop().flatten();
    let coord_rx = rxs.pop().flatten();
    let mut steppers = Vec::with_capacity(n);
    let mut reach = None;
    let mut pipelined = None;
    for (c, rx) in rxs.iter().enumerate() {
        if rx.is_some() {
            let st = make_stepper().map_err(|source| RuntimeError::Setup { cell: c, source })?;
            reach.get_or_insert(st.reach_factor());
            pipelined.get_or_insert(st.config().pipelined_dt);
            steppers.push(Some(st));
        } else {
            steppers.push(None);
        }
    }
    let (reach, pipelined) = match (reach, pipelined) {
        (Some(r), Some(p)) => (r, p),
        _ => {
            let st = make_stepper().map_err(|source| RuntimeError::Setup { cell: 0, source })?;
            (st.reach_factor(), st.config().pipelined_dt)
        }
    };
    // a pipelined time step sends commands and reports directly: a cell that forwarded them
    // down or merged them up the tree would hold its subtree to its own pace every step
    let fanout = if pipelined { 0 } else { cfg.tree_fanout };
    let late_skin = pipelined && cfg.late_rebuild == LateRebuild::All;
    let mut coord_cfg = cfg.clone();
    coord_cfg.tree_fanout = fanout;
    // cells that may move here later find a stepper and their receiver in the pool
    let host = match host {
        Some(h) => {
            let mut spare = Vec::with_capacity(n);
            for (c, r) in h.parked.iter().enumerate() {
                spare.push(match r {
                    Some(_) => Some(make_stepper().map_err(|source| RuntimeError::Setup { cell: c, source })?),
                    None => None,
                });
            }
            let pool = Arc::new(cell::Pool {
                receivers: std::sync::Mutex::new(h.parked),
                steppers: std::sync::Mutex::new(spare),
            });
            Some((h.rx, pool))
        }
        None => None,
    };
    let rt = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(cfg.threads)
        .enable_time()
        .thread_name("csph-worker")
        .build()
        .map_err(|e| RuntimeError::Internal(format!("cannot start {} worker threads: {e}", cfg.threads)))?;
    let writer = match writer_rx {
        Some(writer_rx) => {
            let (ckpt, cfg_w, rule) = (spec.checkpoint_path.clone(), cfg.clone(), spec.stop.clone());
            Some(
                std::thread::Builder::new()
                    .name("csph-writer".into())
                    .spawn(move || {
                        output::writer_loop::<D, _>(n, writer_rx, sink, ckpt, cfg_w, domain, scene_fingerprint, rule)
                    })
                    .map_err(|e| RuntimeError::Internal(format!("cannot start the writer: {e}")))?,
            )
        }
        None => None,
    };
    let epoch = Instant::now();
    let wall_before = state.wall_s;
    let t_now = state.t;
    let gens0 = state.generators.clone();
    let probes = Arc::new(spec.probes.clone());
    let coord = coord_rx.map(|rx| {
        let mut c = Coordinator::new(
            coord_cfg,
            domain,
            reach,
            spec.t_end,
            spec.snapshot_every,
            transport.clone(),
            rx,
            state,
            rank_of[..n].to_vec(),
            spec.probes.clone(),
        );
        c.pipelined = pipelined;
        c.stop = spec.stop.clone();
        c
    });
    let trace_steps = cfg.trace_steps;
    let stop_probe = Arc::new(AtomicBool::new(false));
    // the cells (restored from their lists where a checkpoint holds them), before the
    // runtime runs them
    let mut cells = Vec::with_capacity(n);
    for (c, (((p, lists), st), rx)) in cell_parts
        .into_iter()
        .zip(cell_lists)
        .zip(steppers)
        .zip(rxs)
        .enumerate()
    {
        let (Some(st), Some(rx)) = (st, rx) else {
            continue;
        };
        let mut cell = cell::Cell::new(c, n, p, st, gens0[c], transport.clone(), rx, epoch, trace_steps);
        cell.time = t_now;
        if let Some(l) = lists {
            cell.restore_lists(l)
                .map_err(|source| RuntimeError::Setup { cell: c, source })?;
        }
        cell.pool = host.as_ref().map(|(_, pool)| pool.clone());
        cell.probes = probes.clone();
        cell.tree = tree::Tree::new(n, fanout);
        cell.late_skin = late_skin;
        cell.exchange = cfg.exchange;
        cells.push(cell);
    }
    let outcome = rt.block_on(async {
        let mut handles = Vec::with_capacity(n);
        for cell in cells {
            handles.push(tokio::spawn(cell.run()));
        }
        let host_task = host.map(|(mut hrx, pool)| {
            let exchange = cfg.exchange;
            let transport = transport.clone();
            let probes = probes.clone();
            tokio::spawn(async move {
                let mut adopted = Vec::new();
                let mut errors = Vec::new();
                while let Some(env) = hrx.recv().await {
                    match env.msg {
                        Message::Adopt(a) => {
                            let c = a.cell;
                            let rx = pool.receivers.lock().ok().and_then(|mut r| r.get_mut(c)?.take());
                            let st = pool.steppers.lock().ok().and_then(|mut s| s.get_mut(c)?.take());
                            let (Some(rx), Some(st)) = (rx, st) else {
                                let why = format!(
                                    "rank {}: cell {c} moved here but its receiver or stepper is missing",
                                    transport.local_rank()
                                );
                                let _ = transport.send(n, n, Message::Failed(why.clone()));
                                errors.push(RuntimeError::Internal(why));
                                continue;
                            };
                            let mut cell =
                                cell::Cell::adopt(*a, n, st, transport.clone(), rx, epoch, trace_steps, pool.clone());
                            cell.probes = probes.clone();
                            cell.tree = tree::Tree::new(n, fanout);
                            cell.late_skin = late_skin;
                            cell.exchange = exchange;
                            adopted.push(tokio::spawn(cell.run()));
                        }
                        Message::Done => break,
                        _ => {}
                    }
                }
                (adopted, errors)
            })
        });
        let stop = stop_probe.clone();
        let stop_flag = stop.clone();
        let probe = tokio::spawn(async move {
            let mut delays = Vec::new();
            let period = Duration::from_millis(1);
            while !stop.load(Ordering::Relaxed) {
                tokio::time::sleep(period).await;
                // how long a freshly spawned task waits for a worker while cells compute
                let t = Instant::now();
                if let Ok(d) = tokio::spawn(async move { t.elapsed() }).await {
                    delays.push(d.as_secs_f64());
                }
            }
            delays
        });
        let res = match coord {
            Some(c) => Some(tokio::spawn(c.run()).await),
            None => None,
        };
        let mut errors = Vec::new();
        if let Some(t) = host_task {
            match t.await {
                Ok((adopted, host_errors)) => {
                    handles.extend(adopted);
                    errors.extend(host_errors);
                }
                Err(e) => errors.push(RuntimeError::Internal(format!("host task: {e}"))),
            }
        }
        for h in handles {
            match h.await {
                Ok(Err(e)) => errors.push(RuntimeError::Step(e)),
                Err(e) => errors.push(RuntimeError::Internal(format!("cell task: {e}"))),
                Ok(Ok(())) => {}
            }
        }
        // the cause rather than a cell that was stopped because of it
        let cell_error = errors
            .iter()
            .position(|e| !e.is_consequence())
            .or((!errors.is_empty()).then_some(0))
            .map(|k| errors.swap_remove(k));
        stop_flag.store(true, Ordering::Relaxed);
        let delays = probe.await.unwrap_or_default();
        (res, cell_error, delays)
    });
    // over every job of the run (a resumed run's state holds the jobs' before)
    let wall_s = wall_before + epoch.elapsed().as_secs_f64();
    drop(transport);
    let (res, cell_error, delays) = outcome;
    let Some(res) = res else {
        // a rank without the coordinator: only its cells' fate
        return match cell_error {
            Some(e) => Err(e),
            None => Ok(None),
        };
    };
    let w = writer
        .ok_or_else(|| RuntimeError::Internal("the coordinator's rank has no writer".into()))?
        .join()
        .map_err(|_| RuntimeError::Internal("the writer thread panicked".into()))?;
    let co = match res {
        Ok(Ok(o)) => o,
        Ok(Err(e)) => return Err(RuntimeError::Coordinator(e)),
        Err(e) => return Err(RuntimeError::Internal(format!("coordinator task: {e}"))),
    };
    if let Some(e) = w.error {
        return Err(RuntimeError::Output(e));
    }
    let final_state = w
        .final_frame
        .ok_or_else(|| RuntimeError::Internal("the final state never reached the writer".into()))?;
    let rank_of = co.rank_of;
    Ok(Some(RunResult {
        final_state,
        steps: co.state.step,
        time: co.state.t,
        wall_s,
        rebuilds: co.state.rebuilds,
        redos: co.state.redos,
        band_rounds: co.state.band_rounds,
        late_rebuilds: co.state.late_rebuilds,
        start_totals: co.state.start_totals,
        end_totals: co.state.last_totals,
        load_rows: co.state.load_rows.clone(),
        step_stats: co.state.step_stats.clone(),
        traces: w.traces,
        probe_delay: Latency::of(delays),
        command_latency: Latency::of(co.latencies),
        generators: co.state.generators,
        rank_of,
        emulation: clocks.map(|c| c.report()),
        interrupted: co.interrupted,
        overlap: co.state.overlap_total,
    }))
}
