//! Every message kind of the runtime, in one enum, with serde-serialisable payloads: the
//! transport carries a [`Message`] without looking inside, so an MPI or emulated-network
//! transport only has to serialise it. The payloads are plain data, the coordinator's run
//! state of a checkpoint ([`CoordinatorState`]) included: this module depends on no actor.

use csph_physics::diagnostics::Totals;
use csph_physics::halo::Halo;
use csph_physics::store::{Particles, SolidFields};
use csph_physics::{Matrix, Vector};
use nalgebra::Matrix3;
use serde::{Deserialize, Serialize};

use crate::geometry::Link;
use crate::report::LoadRow;

/// Own particles in transit (migration, output frames, checkpoints): every field a cell needs
/// to continue integrating them, plus the half-step values when they move mid-step.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct ParticleBatch<const D: usize> {
    /// Global ids.
    #[serde(with = "csph_physics::columns")]
    pub id: Vec<u64>,
    /// Material index.
    #[serde(with = "csph_physics::columns")]
    pub material: Vec<u16>,
    /// Position (in the receiving cell's frame for migrants).
    #[serde(with = "csph_physics::columns")]
    pub x: Vec<Vector<D>>,
    /// Velocity.
    #[serde(with = "csph_physics::columns")]
    pub v: Vec<Vector<D>>,
    /// Mass.
    #[serde(with = "csph_physics::columns")]
    pub m: Vec<f64>,
    /// Density.
    #[serde(with = "csph_physics::columns")]
    pub rho: Vec<f64>,
    /// Specific internal energy.
    #[serde(with = "csph_physics::columns")]
    pub e: Vec<f64>,
    /// Smoothing length.
    #[serde(with = "csph_physics::columns")]
    pub h: Vec<f64>,
    /// Pressure.
    #[serde(with = "csph_physics::columns")]
    pub p: Vec<f64>,
    /// Sound speed.
    #[serde(with = "csph_physics::columns")]
    pub c: Vec<f64>,
    /// dv/dt.
    #[serde(with = "csph_physics::columns")]
    pub dvdt: Vec<Vector<D>>,
    /// dρ/dt.
    #[serde(with = "csph_physics::columns")]
    pub drhodt: Vec<f64>,
    /// de/dt.
    #[serde(with = "csph_physics::columns")]
    pub dedt: Vec<f64>,
    /// Pair signal speed.
    #[serde(with = "csph_physics::columns")]
    pub vsig: Vec<f64>,
    /// v½ (migration mid-step only; empty otherwise).
    #[serde(with = "csph_physics::columns")]
    pub v_half: Vec<Vector<D>>,
    /// ρ½ (migration only).
    #[serde(with = "csph_physics::columns")]
    pub rho_half: Vec<f64>,
    /// e½ (migration only).
    #[serde(with = "csph_physics::columns")]
    pub e_half: Vec<f64>,
    /// Kernel-sum density calibration κ (scenes with the kernel-sum density update; empty
    /// otherwise).
    #[serde(default)]
    #[serde(with = "csph_physics::columns")]
    pub density_scale: Vec<f64>,
    /// Solid block (scenes with strength or damage models; `None` otherwise).
    #[serde(default)]
    pub solid: Option<SolidFields<D>>,
    /// S½ (solid scenes, migration only).
    #[serde(default)]
    #[serde(with = "csph_physics::columns")]
    pub s_half: Vec<Matrix3<f64>>,
}

impl<const D: usize> ParticleBatch<D> {
    /// Number of particles.
    pub fn len(&self) -> usize {
        self.id.len()
    }

    /// True when empty.
    pub fn is_empty(&self) -> bool {
        self.id.is_empty()
    }

    /// Appends particle `i` of `p`, displaced by `-shift`, with its half-step values if given.
    pub fn push_from(&mut self, p: &Particles<D>, i: usize, shift: &Vector<D>, half: Option<(&Vector<D>, f64, f64)>) {
        self.id.push(p.id[i]);
        self.material.push(p.material[i]);
        self.x.push(p.x[i] - shift);
        self.v.push(p.v[i]);
        self.m.push(p.m[i]);
        self.rho.push(p.rho[i]);
        self.e.push(p.e[i]);
        self.h.push(p.h[i]);
        self.p.push(p.p[i]);
        self.c.push(p.c[i]);
        self.dvdt.push(p.dvdt[i]);
        self.drhodt.push(p.drhodt[i]);
        self.dedt.push(p.dedt[i]);
        self.vsig.push(p.vsig[i]);
        if let Some((v, r, e)) = half {
            self.v_half.push(*v);
            self.rho_half.push(r);
            self.e_half.push(e);
        }
        if let Some(k) = p.density_scale.as_ref() {
            self.density_scale.push(k[i]);
        }
        if let Some(sf) = p.solid.as_ref() {
            self.solid.get_or_insert_with(SolidFields::default).push_copy(sf, i);
        }
    }

    /// Appends the half-step stress of the particle last pushed (solid scenes, mid-step).
    pub fn push_s_half(&mut self, s: Matrix3<f64>) {
        self.s_half.push(s);
    }

    /// The half-step stress of particle `k` (its current stress when none was carried).
    pub fn s_half_of(&self, k: usize) -> Matrix3<f64> {
        self.s_half
            .get(k)
            .copied()
            .or_else(|| self.solid.as_ref().map(|sf| sf.s[k]))
            .unwrap_or_else(Matrix3::zeros)
    }

    /// All particles of a store (no half-step values).
    pub fn of(p: &Particles<D>) -> Self {
        let mut b = Self::default();
        for i in 0..p.len() {
            b.push_from(p, i, &Vector::zeros(), None);
        }
        b
    }

    /// Appends particle `k` of the batch to a store (and its half-step values to `half`).
    pub fn append_to(
        &self,
        k: usize,
        p: &mut Particles<D>,
        half: Option<(&mut Vec<Vector<D>>, &mut Vec<f64>, &mut Vec<f64>)>,
    ) {
        if self.solid.is_some() {
            p.enable_solid();
        }
        p.push(
            self.id[k],
            self.material[k],
            self.x[k],
            self.v[k],
            self.m[k],
            self.rho[k],
            self.e[k],
        );
        let j = p.len() - 1;
        p.h[j] = self.h[k];
        p.p[j] = self.p[k];
        p.c[j] = self.c[k];
        p.dvdt[j] = self.dvdt[k];
        p.drhodt[j] = self.drhodt[k];
        p.dedt[j] = self.dedt[k];
        p.vsig[j] = self.vsig[k];
        if let Some(&kappa) = self.density_scale.get(k) {
            p.density_scale_column()[j] = kappa;
        }
        if let (Some(from), Some(to)) = (self.solid.as_ref(), p.solid.as_mut()) {
            to.set_last_from(from, k);
        }
        if let Some((v, r, e)) = half {
            v.push(self.v_half.get(k).copied().unwrap_or(self.v[k]));
            r.push(self.rho_half.get(k).copied().unwrap_or(self.rho[k]));
            e.push(self.e_half.get(k).copied().unwrap_or(self.e[k]));
        }
    }

    /// Appends every particle of `other`.
    pub fn extend(&mut self, other: &Self) {
        self.id.extend_from_slice(&other.id);
        self.material.extend_from_slice(&other.material);
        self.x.extend_from_slice(&other.x);
        self.v.extend_from_slice(&other.v);
        self.m.extend_from_slice(&other.m);
        self.rho.extend_from_slice(&other.rho);
        self.e.extend_from_slice(&other.e);
        self.h.extend_from_slice(&other.h);
        self.p.extend_from_slice(&other.p);
        self.c.extend_from_slice(&other.c);
        self.dvdt.extend_from_slice(&other.dvdt);
        self.drhodt.extend_from_slice(&other.drhodt);
        self.dedt.extend_from_slice(&other.dedt);
        self.vsig.extend_from_slice(&other.vsig);
        self.v_half.extend_from_slice(&other.v_half);
        self.rho_half.extend_from_slice(&other.rho_half);
        self.e_half.extend_from_slice(&other.e_half);
        self.density_scale.extend_from_slice(&other.density_scale);
        if let Some(o) = other.solid.as_ref() {
            let sf = self.solid.get_or_insert_with(SolidFields::default);
            for i in 0..o.len() {
                sf.push_copy(o, i);
            }
        }
        self.s_half.extend_from_slice(&other.s_half);
    }

    /// The store these particles make (for a cell restored from a checkpoint).
    pub fn to_particles(&self, with_gradients: bool) -> Particles<D> {
        let mut p = Particles::new(with_gradients);
        for k in 0..self.len() {
            self.append_to(k, &mut p, None);
        }
        p
    }
}

/// State refresh of a halo between rebuilds: the fields the pair loop reads that change, in
/// the order of the last full halo.
#[derive(Clone, Debug, Default, Serialize, Deserialize)]
pub struct HaloState<const D: usize> {
    /// Position (shifted into the receiver's frame).
    #[serde(with = "csph_physics::columns")]
    pub x: Vec<Vector<D>>,
    /// Velocity.
    #[serde(with = "csph_physics::columns")]
    pub v: Vec<Vector<D>>,
    /// Density.
    #[serde(with = "csph_physics::columns")]
    pub rho: Vec<f64>,
    /// Pressure.
    #[serde(with = "csph_physics::columns")]
    pub p: Vec<f64>,
    /// Sound speed.
    #[serde(with = "csph_physics::columns")]
    pub c: Vec<f64>,
    /// Specific internal energy.
    #[serde(with = "csph_physics::columns")]
    pub e: Vec<f64>,
    /// Smoothing length.
    #[serde(with = "csph_physics::columns")]
    pub h: Vec<f64>,
    /// In-plane deviatoric stress (solid scenes; empty otherwise).
    #[serde(default)]
    #[serde(with = "csph_physics::columns")]
    pub s: Vec<Matrix<D>>,
    /// Failed flags (solid scenes).
    #[serde(default)]
    pub failed: Vec<bool>,
    /// Kernel tensors (the anisotropic stretch-following kernel only; empty otherwise).
    #[serde(default)]
    #[serde(with = "csph_physics::columns")]
    pub kernel_h: Vec<Matrix<D>>,
}

/// Gradients of halo particles (second-order CSPH), in halo order.
#[derive(Clone, Debug, Default, Serialize, Deserialize)]
pub struct HaloGradients<const D: usize> {
    /// ∇ρ.
    #[serde(with = "csph_physics::columns")]
    pub rho: Vec<Vector<D>>,
    /// ∇p.
    #[serde(with = "csph_physics::columns")]
    pub p: Vec<Vector<D>>,
    /// ∇v.
    #[serde(with = "csph_physics::columns")]
    pub v: Vec<Matrix<D>>,
    /// Kernel-gradient correction matrices (corrected schemes; empty otherwise).
    #[serde(with = "csph_physics::columns")]
    pub kcorr: Vec<Matrix<D>>,
    /// Deformation gradients of the hourglass control (scenes that enable it; empty
    /// otherwise).
    pub f_def: Vec<Option<Matrix<D>>>,
}

/// The coordinator's decision for the next step.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct StepCommand<const D: usize> {
    /// Step number about to be taken (1-based; 0 is the initial force pass).
    pub step: u64,
    /// Time step (0 for the initial pass).
    pub dt: f64,
    /// Rebuild (re-assign particles, new halos) in this step.
    pub rebuild: bool,
    /// New generators of every cell, applied at this (rebuild) step.
    pub generators: Option<Vec<Vector<D>>>,
    /// Before stepping, send the current particles to the writer as snapshot k.
    pub snapshot: Option<usize>,
    /// Before stepping, send the current particles to the writer for a checkpoint.
    pub checkpoint: bool,
    /// Report totals at the end of this step.
    pub want_totals: bool,
    /// Stop: send the final particles to the writer and end.
    pub stop: bool,
    /// New rank of every cell, applied before this (rebuild) step: a cell whose rank changes
    /// moves there with its particles ([`Message::Adopt`]); `None`: placement unchanged.
    pub placement: Option<Vec<u32>>,
    /// After this step, offer a candidate for every probe (some probe is due).
    #[serde(default)]
    pub probe: bool,
    /// Pipelined time step only: the step just taken ran on a pair list that the test after
    /// its drift found stale somewhere. Before this command, every cell restores its state
    /// from before that step and takes it again as a rebuild step on these generators (the
    /// ones in effect for it).
    #[serde(default)]
    pub redo: Option<Vec<Vector<D>>>,
    /// Rebuild steps: a halo band expected to be at least the exact one (from the cells'
    /// last reported smoothing lengths, with a margin). The cells draw their link needs for
    /// it and send them with their geometry report, saving a round; the coordinator filters
    /// them at the exact band, or asks again with the exact band where the hint fell short.
    #[serde(default)]
    pub band_hint: Option<f64>,
    /// Rebuild steps: the reference velocity of the skin test from this rebuild on
    /// ([`csph_physics::stepper::SkinFrame`]), the same for every cell: the mid-range of all
    /// cells' velocities in their last end-of-step reports (`None`: keep the current one).
    #[serde(default)]
    pub frame_velocity: Option<Vector<D>>,
    /// Late rebuild (pipelined time step): this step runs on the current pair list and halos,
    /// which the two-step look-ahead expects to hold through it, and rebuilds at its end, for
    /// the next step, on `generators`. The geometry and link needs leave right after the
    /// drift (the positions are final then), so the links round runs while the cells compute
    /// their forces; after the kick each cell migrates its particles, rebuilds its list and
    /// chooses its halos, and the next step sends full halos after its drift.
    #[serde(default)]
    pub late: bool,
}

/// What a cell reports right after the drift and state phase of a step when the time step is
/// pipelined ([`csph_physics::stepper::StepperConfig::pipelined_dt`]): the coordinator
/// decides the next step from these while the cells run their force passes.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct EarlyReport {
    /// The reporting cell.
    pub cell: u32,
    /// The step under way.
    pub step: u64,
    /// Largest stable next step of this cell from its predicted state (∞ when empty).
    pub dt: f64,
    /// The look-ahead skin test for the next step (from the predicted state and the
    /// previous rates: a prediction, checked after the next drift): the mask of the skin-test
    /// frames it fails in this cell ([`csph_physics::stepper::FRAMES_ALL`]: all of them).
    pub rebuild: u8,
    /// The same test as the next step's drift would take it, predicted
    /// ([`csph_physics::stepper::Stepper::rebuild_frames_two_ahead`]): where every frame fails
    /// in some cell but the one-step test holds, the next step rebuilds late, at its end.
    #[serde(default)]
    pub rebuild2: u8,
    /// The skin-test frames in which this step's pair list is stale here (test after the
    /// drift): where every frame fails in some cell, the step must be redone.
    pub stale: u8,
}

/// What a cell reports at the end of every step.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct StepReport<const D: usize> {
    /// The reporting cell.
    pub cell: u32,
    /// Step just finished.
    pub step: u64,
    /// Largest stable next step of this cell (∞ when empty).
    pub dt: f64,
    /// The skin-test frames in which this cell's pair lists may break within a step of size
    /// `dt` (a mask; the lists are rebuilt when every frame fails in some cell).
    pub rebuild: u8,
    /// Totals, when asked for.
    pub totals: Option<Totals<D>>,
    /// Own particles.
    pub n: usize,
    /// RMS distance of the own particles from the generator (0 when empty): the cell's
    /// extent, the balancer's length scale.
    pub radius: f64,
    /// Largest own smoothing length at the end of the step (0 when empty): the coordinator's
    /// hint for the next rebuild's halo band.
    #[serde(default)]
    pub h_max: f64,
    /// Component-wise smallest and largest own velocity at the end of the step (+∞ and −∞
    /// when empty): the coordinator's mid-range reference velocity for the skin test.
    pub v_range: (Vector<D>, Vector<D>),
    /// Mass-weighted displacement of the cell's matter in this step, `Σ m v½ dt / Σ m`.
    pub flow: Vector<D>,
    /// Seconds computing in this step.
    pub compute_s: f64,
    /// Seconds waiting for messages.
    pub wait_s: f64,
    /// Seconds packing/unpacking/sending messages.
    pub exchange_s: f64,
    /// Pairs in the cell's own pair list after the step (each evaluated once per pass).
    pub own_pairs: u64,
    /// Pairs between its particles and its halos after the step.
    pub halo_pairs: u64,
    /// Wall seconds of the whole step (from receiving the command to reporting).
    pub total_s: f64,
    /// Seconds between the coordinator sending the command and the cell receiving it.
    pub command_latency_s: f64,
    /// When the command asked for it: this cell's candidate for every probe (in probe order).
    pub probes: Vec<Option<crate::probe::ProbeSample>>,
    /// The step's communication-overlap books.
    #[serde(default)]
    pub overlap: crate::report::OverlapBooks,
}

/// What a cell reports on a rebuild step before the halo band is set.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct GeometryReport<const D: usize> {
    /// `(cell, largest own smoothing length)` of every cell of the sender's subtree.
    pub h_max: Vec<(u32, f64)>,
    /// The band hint of the step command, when every cell of the subtree drew its link needs
    /// for it; `needs` then holds them all.
    pub hint: Option<f64>,
    /// The subtree's link needs for `hint` (empty without one).
    pub needs: Vec<crate::geometry::LinkNeed<D>>,
}

/// The neighbour links of one cell after a rebuild decision.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct Topology<const D: usize> {
    /// This cell's links, sorted by (peer, offset).
    pub links: Vec<Link<D>>,
    /// Per link (in the order of `links`): a bound on the largest smoothing length of the
    /// peer cell after the migration (the largest over the peer and the cells linked to it,
    /// where its migrants come from). A pair `(i, j)` is listed when
    /// `|x_ij| < reach_factor · (h_i + h_j)/2`, so particle `i` goes into a link's halo only
    /// within `reach_factor · (h_i + peer_h)/2` of the bisector.
    pub peer_h: Vec<f64>,
    /// The bound on this cell's own largest smoothing length after the migration that its
    /// peers' halo choice assumes. A late rebuild draws the links from the smoothing lengths
    /// predicted at the drift; a cell that ends its step above this bound declares its next
    /// step's list stale (the step is then redone as a rebuild step).
    #[serde(default)]
    pub own_h: f64,
    /// The cells that send this cell migrants at this rebuild, ascending: it awaits one batch
    /// from each (a peer with none for it sends nothing, so no cell waits on an empty batch).
    #[serde(default)]
    pub senders: Vec<u32>,
}

/// What a frame sent to the writer is for.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub enum FramePurpose {
    /// Snapshot number k.
    Snapshot(usize),
    /// A checkpoint.
    Checkpoint,
    /// The final state.
    Final,
}

/// A cell's particles for the writer.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct Frame<const D: usize> {
    /// What for.
    pub purpose: FramePurpose,
    /// Time.
    pub time: f64,
    /// Steps taken.
    pub step: u64,
    /// Particles (in the cell's frame, not wrapped).
    pub particles: ParticleBatch<D>,
    /// Pair-list rebuilds this cell did.
    pub rebuilds: u64,
    /// A checkpoint's frame: the cell's pair lists and halos, so that a resumed run needs
    /// no rebuild at the checkpoint and takes the steps the uninterrupted run takes.
    #[serde(default)]
    pub lists: Option<Box<CellLists<D>>>,
}

/// What a cell carries from step to step besides its particles: the state of its last
/// pair-list build (from which its own list is made again, [`csph_physics::stepper::BuildState`]), its links, the
/// members it sends on each link, the halos it last received and its own–halo pair lists.
/// A cell restored from it takes its next step as if it had never stopped.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct CellLists<const D: usize> {
    /// The stepper's last build.
    pub build: csph_physics::stepper::BuildState<D>,
    /// Links of the last rebuild.
    pub links: Vec<Link<D>>,
    /// Per link: the indices of the members sent on it.
    pub send_idx: Vec<Vec<u32>>,
    /// Per link: the halo last received on it.
    pub halos: Vec<Halo<D>>,
    /// Per link: the own–halo pairs.
    pub halo_pairs: Vec<Vec<[u32; 2]>>,
    /// The last step ended with a late rebuild: the next sends full halos.
    pub full_due: bool,
    /// The last late rebuild's smoothing lengths outgrew its links' bound.
    pub h_short: bool,
}

/// One entry of a cell's timeline.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct TraceEvent {
    /// Phase name.
    pub name: std::borrow::Cow<'static, str>,
    /// compute | wait | exchange.
    pub cat: std::borrow::Cow<'static, str>,
    /// Start, µs since the run started.
    pub ts_us: f64,
    /// Duration, µs.
    pub dur_us: f64,
    /// Step.
    pub step: u64,
}

/// Every message of the runtime.
// The particle-carrying variants hold a few hundred bytes of Vec headers; a message is moved
// once per send, so boxing them would cost an allocation per message for nothing.
#[allow(clippy::large_enum_variant)]
#[derive(Clone, Debug, Serialize, Deserialize)]
pub enum Message<const D: usize> {
    /// Coordinator → cell: the next step, down the tree ([`crate::tree`]); a command that
    /// re-places cells on ranks goes to every cell directly.
    Step(StepCommand<D>),
    /// Coordinator → cell (rebuild steps), down the tree ([`crate::tree`]): neighbour links
    /// and halo band of every cell of the receiver's subtree, by cell.
    Topology(Vec<(u32, Topology<D>)>),
    /// Coordinator → everyone: stop now (another actor failed).
    Abort(String),
    /// Cell → its parent in the tree: the end-of-step reports of the sender's subtree.
    Reports(Vec<StepReport<D>>),
    /// Cell → coordinator (pipelined time step): the next step's candidates, mid-step.
    Early(EarlyReport),
    /// Cell → its parent (rebuild steps): the smoothing lengths of the sender's subtree,
    /// and its link needs for the command's band hint.
    Geometry(GeometryReport<D>),
    /// Coordinator → cell, down the tree (rebuild steps without a band hint, or whose hint
    /// fell short): the band `reach_factor · h_max` (global) about each bisector within which
    /// a particle needs a link.
    Band(f64),
    /// Cell → its parent (rebuild steps): the links the particles of the sender's subtree
    /// need ([`crate::geometry::link_needs`]).
    Needs(Vec<crate::geometry::LinkNeed<D>>),
    /// Cell → coordinator: a phase failed (bad particle state, ...).
    Failed(String),
    /// Cell → cell (rebuild steps): particles now nearest to the receiver (possibly none).
    Migrate {
        /// Step.
        step: u64,
        /// Particles, already in the receiver's frame.
        batch: ParticleBatch<D>,
    },
    /// Cell → cell (rebuild steps): the full halo along one link.
    HaloFull {
        /// Step.
        step: u64,
        /// The sender's link offset (the receiver's link is the negative).
        offset: Vector<D>,
        /// Halo particles in the receiver's frame.
        halo: Halo<D>,
    },
    /// Cell → cell: state refresh of the halo along one link.
    HaloState {
        /// Step.
        step: u64,
        /// The sender's link offset.
        offset: Vector<D>,
        /// New state, in the order of the last full halo.
        state: HaloState<D>,
    },
    /// Cell → cell (second order): gradients of the halo along one link.
    HaloGrad {
        /// Step.
        step: u64,
        /// The sender's link offset.
        offset: Vector<D>,
        /// Gradients in halo order.
        grad: HaloGradients<D>,
    },
    /// Cell → writer: particles for a snapshot, checkpoint or the end.
    Frame(Box<Frame<D>>),
    /// Cell → writer (at the end): its timeline.
    Trace(Vec<TraceEvent>),
    /// Coordinator → writer: new probe records `(probe index, [t, values…])`.
    ProbeRows(Vec<(u32, Vec<f64>)>),
    /// Coordinator → writer: the run state for a checkpoint.
    CheckpointMeta(Box<CoordinatorState<D>>),
    /// Coordinator → writer: everything is done. Coordinator → a rank's host (MPI): no more
    /// cells will move to this rank.
    Done,
    /// Cell → coordinator (bulk-synchronous exchange): the cell finished exchange `phase` of
    /// the step tagged `step`.
    Barrier {
        /// Step tag (a redo's carries its bit).
        step: u64,
        /// Exchange within the step.
        phase: u8,
    },
    /// Coordinator → every cell: all cells reached the barrier.
    BarrierGo {
        /// Step tag.
        step: u64,
        /// Exchange within the step.
        phase: u8,
    },
    /// Cell → the host of the rank it moves to (MPI): the cell's whole state at the start of
    /// a step, from which the host there starts the cell's actor again.
    Adopt(Box<Adoption<D>>),
}

/// A cell moving to another rank: everything its actor carries from step to step (the same
/// state a checkpoint keeps of it) and the command of the step it is about to take.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct Adoption<const D: usize> {
    /// The cell.
    pub cell: usize,
    /// Its time.
    pub time: f64,
    /// Its generator.
    pub generator: Vector<D>,
    /// Pair-list rebuilds it did so far.
    pub rebuilds: u64,
    /// Steps it took so far.
    pub steps: u64,
    /// Particles it saw fail so far (damage).
    pub failures: u64,
    /// Particle-steps its compatible energy update was held at its floor so far.
    #[serde(default)]
    pub energy_floored: u64,
    /// Work the moving walls did on its particles so far.
    #[serde(default)]
    pub wall_work: f64,
    /// Whether its particle store carries gradients.
    pub gradients: bool,
    /// Its particles.
    pub particles: ParticleBatch<D>,
    /// The step it is about to take (snapshot and checkpoint already done by the old host).
    pub command: StepCommand<D>,
}

/// Everything the coordinator carries from step to step (what a checkpoint stores besides
/// the particles).
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct CoordinatorState<const D: usize> {
    /// Time.
    pub t: f64,
    /// Steps completed.
    pub step: u64,
    /// Next snapshot time.
    pub next_out: f64,
    /// Snapshots decided so far.
    pub n_out: usize,
    /// Generators.
    pub generators: Vec<Vector<D>>,
    /// Links of the last rebuild.
    pub links: Vec<Vec<Link<D>>>,
    /// Generators to apply at the next rebuild.
    pub pending: Option<Vec<Vector<D>>>,
    /// The step at which `pending` was decided, and the balancing part of that move (it
    /// becomes `balance_prev` when the move is applied).
    #[serde(default)]
    pub pending_since: Option<(u64, Vec<Vector<D>>)>,
    /// Σ matter displacement per cell since the last applied generator move.
    pub flow_acc: Vec<Vector<D>>,
    /// Σ compute seconds per cell since the last balance.
    pub compute_acc: Vec<f64>,
    /// Σ wall seconds per cell since the last balance.
    pub total_acc: Vec<f64>,
    /// Σ exchange seconds per cell since the last balance (the `busy` load).
    pub exchange_acc: Vec<f64>,
    /// Σ (own pairs, halo pairs, particles) per cell since the last balance (the `pairs` load).
    pub work_acc: Vec<[f64; 3]>,
    /// Totals at the start.
    pub start_totals: Option<Totals<D>>,
    /// Totals of the last step.
    pub last_totals: Option<Totals<D>>,
    /// Balancing history.
    pub load_rows: Vec<LoadRow>,
    /// Collective rebuild steps so far (redone steps included).
    pub rebuilds: u64,
    /// Steps redone because the pair list was stale after the drift (pipelined time step).
    #[serde(default)]
    pub redos: u64,
    /// Rebuild rounds that took the band round: without a band hint (the initial pass, a
    /// redo, the first rebuild of a run) or with one short of the exact band.
    #[serde(default)]
    pub band_rounds: u64,
    /// Of the rebuilds, those taken at the end of a step ([`StepCommand::late`]).
    #[serde(default)]
    pub late_rebuilds: u64,
    /// Largest smoothing length in the cells' last end-of-step reports (0: none yet): the
    /// next rebuild's band hint is `config.band_hint · reach · h_max`.
    #[serde(default)]
    pub h_max: f64,
    /// Mid-range of the velocities in the cells' last end-of-step reports (`None`: none yet):
    /// the next rebuild's reference velocity for the skin test.
    #[serde(default)]
    pub frame_velocity: Option<Vector<D>>,
    /// The command for the next step (stored in a checkpoint; the resumed run starts with it).
    pub next: Option<StepCommand<D>>,
    /// Per probe: the time of its next record.
    #[serde(default)]
    pub probe_next: Vec<f64>,
    /// Per probe: its records `[t, values…]` so far.
    #[serde(default)]
    pub probe_rows: Vec<Vec<Vec<f64>>>,
    /// Per cell: the balancing part of the last generator move (second-order diffusion).
    #[serde(default)]
    pub balance_prev: Vec<Vector<D>>,
    /// The step that closed the last balancing window (0: none yet). Read only with
    /// `config.balance_trigger`, whose windows do not fall on multiples of K.
    #[serde(default)]
    pub window_start: u64,
    /// The numbers of every step so far (a resumed run's `steps.csv` continues them).
    #[serde(default)]
    pub step_stats: Vec<crate::report::StepStat>,
    /// Wall seconds the run took so far, over every job it ran in (a resumed run's
    /// throughput counts them all).
    #[serde(default)]
    pub wall_s: f64,
    /// Per cell: the communication-overlap books since the last balance.
    #[serde(default)]
    pub overlap_acc: Vec<crate::report::OverlapBooks>,
    /// The run's communication-overlap books, over every cell and step.
    #[serde(default)]
    pub overlap_total: crate::report::OverlapBooks,
    /// On emulated ranks, the emulator's record so far (set for a checkpoint; a resumed run
    /// continues it and, by default, the emulation itself).
    #[serde(default)]
    pub emulation: Option<crate::emulate::EmulationReport>,
}

impl<const D: usize> CoordinatorState<D> {
    /// The state before the initial pass.
    pub fn new(generators: Vec<Vector<D>>) -> Self {
        let n = generators.len();
        CoordinatorState {
            t: 0.0,
            step: 0,
            next_out: 0.0,
            n_out: 0,
            generators,
            links: vec![Vec::new(); n],
            pending: None,
            pending_since: None,
            flow_acc: vec![Vector::zeros(); n],
            compute_acc: vec![0.0; n],
            total_acc: vec![0.0; n],
            exchange_acc: vec![0.0; n],
            work_acc: vec![[0.0; 3]; n],
            start_totals: None,
            last_totals: None,
            load_rows: Vec::new(),
            rebuilds: 0,
            redos: 0,
            band_rounds: 0,
            late_rebuilds: 0,
            h_max: 0.0,
            frame_velocity: None,
            next: None,
            probe_next: Vec::new(),
            probe_rows: Vec::new(),
            balance_prev: Vec::new(),
            window_start: 0,
            step_stats: Vec::new(),
            wall_s: 0.0,
            overlap_acc: vec![Default::default(); n],
            overlap_total: Default::default(),
            emulation: None,
        }
    }

    /// This state continued on another decomposition, whose cells start at `generators`:
    /// the timeline (time, step, snapshots, the next step's size), the start totals, the
    /// probe records and the histories carry over; what belongs to the old cells (links,
    /// accumulators of the balancing window, a pending move) starts afresh, with a
    /// balancing window that opens now. The next step rebuilds on the new generators.
    pub fn continued(&self, generators: Vec<Vector<D>>) -> Self {
        let mut s = CoordinatorState::new(generators.clone());
        s.t = self.t;
        s.step = self.step;
        s.next_out = self.next_out;
        s.n_out = self.n_out;
        s.start_totals = self.start_totals;
        s.last_totals = self.last_totals;
        s.load_rows = self.load_rows.clone();
        s.rebuilds = self.rebuilds;
        s.redos = self.redos;
        s.band_rounds = self.band_rounds;
        s.late_rebuilds = self.late_rebuilds;
        s.h_max = self.h_max;
        s.frame_velocity = self.frame_velocity;
        s.probe_next = self.probe_next.clone();
        s.probe_rows = self.probe_rows.clone();
        s.window_start = self.step;
        s.step_stats = self.step_stats.clone();
        s.wall_s = self.wall_s;
        s.overlap_total = self.overlap_total;
        s.emulation = self.emulation.clone();
        s.next = self.next.as_ref().map(|c| StepCommand {
            rebuild: true,
            generators: Some(generators),
            snapshot: None,
            checkpoint: false,
            stop: false,
            placement: None,
            probe: !self.probe_next.is_empty(),
            redo: None,
            band_hint: None,
            late: false,
            ..c.clone()
        });
        s
    }
}

impl<const D: usize> StepCommand<D> {
    /// The command of step `step` that does nothing but step: no rebuild, snapshot,
    /// checkpoint or probe; totals wanted.
    pub fn plain(step: u64) -> Self {
        StepCommand {
            step,
            dt: 0.0,
            rebuild: false,
            generators: None,
            snapshot: None,
            checkpoint: false,
            want_totals: true,
            stop: false,
            placement: None,
            probe: false,
            redo: None,
            band_hint: None,
            frame_velocity: None,
            late: false,
        }
    }

    /// The command of step `step` (of size `dt`) with which a run continues from a
    /// checkpoint of the single-cell driver: a rebuild, totals and probe samples wanted.
    pub fn continuing(step: u64, dt: f64, probes: bool) -> Self {
        StepCommand {
            dt,
            rebuild: true,
            probe: probes,
            ..Self::plain(step)
        }
    }
}

impl<const D: usize> Message<D> {
    /// True for the neighbour-to-neighbour data messages (what a network delay applies to).
    pub fn is_halo(&self) -> bool {
        matches!(
            self,
            Message::HaloFull { .. } | Message::HaloState { .. } | Message::HaloGrad { .. } | Message::Migrate { .. }
        )
    }

    /// A short name for errors.
    pub fn kind(&self) -> &'static str {
        match self {
            Message::Step(_) => "step",
            Message::Topology(_) => "topology",
            Message::Abort(_) => "abort",
            Message::Reports(_) => "reports",
            Message::Early(_) => "early-report",
            Message::Geometry(_) => "geometry",
            Message::Band(_) => "band",
            Message::Needs(_) => "needs",
            Message::Failed(_) => "failed",
            Message::Migrate { .. } => "migrate",
            Message::HaloFull { .. } => "halo-full",
            Message::HaloState { .. } => "halo-state",
            Message::HaloGrad { .. } => "halo-grad",
            Message::Frame(_) => "frame",
            Message::Trace(_) => "trace",
            Message::ProbeRows(_) => "probe-rows",
            Message::CheckpointMeta(_) => "checkpoint-meta",
            Message::Done => "done",
            Message::Barrier { .. } => "barrier",
            Message::BarrierGo { .. } => "barrier-go",
            Message::Adopt(_) => "adopt",
        }
    }
}
