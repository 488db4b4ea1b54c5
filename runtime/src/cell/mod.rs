//! The cell actor: owns one Voronoi cell's particles and stepper and runs the phases of a
//! step, exchanging halos with its neighbours while it computes its own pairs.
//!
//! Per step (command `{dt, rebuild}` from the coordinator):
//! 1. kick–drift, state; on a rebuild step: find each particle's new cell (its nearest
//!    generator image) and report h_max and the links the particles need, send the leavers
//!    and sort and pair the particles that stay, receive the new links (and the cells that
//!    send this one migrants; a band round first where the hint fell short), check that
//!    every leaver went along a link, take the migrants, pair them, choose the halo members
//!    per link and send full halos; otherwise send state refreshes in the same order;
//! 2. own pairs (`forces_local`) while the halos are in flight;
//! 3. await the halos (rebuild steps: own–halo pairs per link), `forces_external` per link
//!    in link order (so the arithmetic does not depend on arrival order);
//! 4. kick, state, report `max_dt`, the look-ahead skin test, totals and timings.
//!
//! Second order adds a gradient exchange: gradients_local → await state halos →
//! gradients_external → send gradient halos → forces_local → await → forces_external.
//!
//! **Pipelined time step** (the scene's `method.pipelined_dt`): right after phase 1 (on a
//! rebuild step, before its rounds) the cell sends the coordinator an early report: its
//! candidate for the next step from the predicted state, the look-ahead skin test for that
//! step, and whether this step's own pair list is already stale (the exact test after the
//! drift). The coordinator decides the next command from those while the cells run phases
//! 2–4, so a cell that finishes its step usually finds the next command waiting: cells are held to each other's pace only through their halos,
//! not through a barrier over all cells. Before a plain step the cell keeps a copy of its
//! state; when a command says the last step's list was stale somewhere, every cell restores
//! that copy and takes the step again as a rebuild step (its messages tagged apart from the
//! first attempt's), then goes on with the command.
//!
//! **Late rebuild** (`decomposition.late_rebuild`, pipelined only): a step commanded late
//! runs on its current list; right after its drift the cell sends its geometry and link
//! needs (the positions are final then), and after the kick it takes its links, migrates
//! whole particles, rebuilds its list and chooses its halos; the next step sends full halos
//! after its drift. A redo of either step restores the state kept before it and rebuilds
//! early.
//!
//! On an emulated network ([`crate::emulate`]) every phase is booked in virtual seconds: a
//! compute or exchange phase costs the CPU time it used on its thread, a wait lasts until the
//! virtual arrival of the awaited messages.

//!
//! The parts, by phase:
//! * this module — the actor: its state, construction and adoption, the mailbox loop that
//!   takes one command after another, frames to the writer;
//! * `step` — one step as a list of phases (drift, halo send, own pairs while the halos
//!   are in flight, halo pairs, kick, report) and the early report;
//! * `halo` — halos: choosing their members, packing and sending, receiving and unpacking,
//!   the halo pair lists;
//! * `rebuild` — a rebuild's rounds: geometry report, links, migration, pair list;
//! * `redo` — the state kept before a plain step of a pipelined run, and the redo from it;
//! * `fault` — the faults injected for the tests of the failure paths;
//! * `moves` — a cell that moves to another rank (MPI) or across the emulated network;
//! * `mailbox` — sending, self-delivery and awaiting messages (with the tree's gathers);
//! * `books` — the time books: every phase as compute, wait or exchange.

mod books;
mod fault;
mod halo;
mod mailbox;
mod moves;
mod rebuild;
mod redo;
mod step;

use std::sync::Arc;
use std::time::Instant;

use csph_physics::boundary::Domain;
use csph_physics::cell_stepper::BoxedStepper;
use csph_physics::halo::Halo;
use csph_physics::store::Particles;
use csph_physics::{PhysicsError, Vector};

use crate::config::ExchangeStrategy;
use crate::emulate::ActorClock;
use crate::error::{FailureKind, StepFailure};
use crate::geometry::Link;
use crate::message::{Adoption, CellLists, Frame, FramePurpose, Message, ParticleBatch, StepCommand, TraceEvent};
use crate::probe::ProbeSpec;
use crate::report::OverlapBooks;
use crate::transport::{Envelope, Transport};
use crate::tree::Tree;

use self::books::{Cat, Stamp};
use self::redo::Saved;

/// The receivers and steppers of the cells that are not on this process now (MPI): a cell
/// that moves away leaves its own here, and the host that adopts a cell takes them.
pub(crate) struct Pool<const D: usize, R> {
    pub receivers: std::sync::Mutex<Vec<Option<R>>>,
    pub steppers: std::sync::Mutex<Vec<Option<BoxedStepper<D>>>>,
}

/// How a cell actor ended.
pub(crate) enum Exit {
    /// The run ended (stop command).
    Done,
    /// The cell moved to another rank.
    Moved,
}

/// One cell actor.
pub(crate) struct Cell<const D: usize, T: Transport<D>> {
    pub id: usize,
    pub coordinator: usize,
    pub writer: usize,
    pub p: Particles<D>,
    pub stepper: BoxedStepper<D>,
    /// The real box (for lattice shifts); the stepper's own domain wraps nothing.
    pub domain: Domain<D>,
    pub generator: Vector<D>,
    pub links: Vec<Link<D>>,
    send_idx: Vec<Vec<u32>>,
    halos: Vec<Halo<D>>,
    halo_pairs: Vec<Vec<[u32; 2]>>,
    pub transport: Arc<T>,
    pub rx: T::Rx,
    pending: Vec<Envelope<D>>,
    pub time: f64,
    pub epoch: Instant,
    pub trace_steps: u64,
    trace: Vec<TraceEvent>,
    step: u64,
    compute_s: f64,
    wait_s: f64,
    exchange_s: f64,
    /// Virtual clock (emulated network only).
    clock: Option<ActorClock>,
    /// Virtual time up to which the clock's advance has been booked: every virtual second
    /// of a cell lands in exactly one of compute / wait / exchange, so the books add up.
    booked_to: f64,
    /// Where the books of the next step report start (the end of the last report's).
    last_report: Stamp,
    /// The rank the cell is on.
    rank: usize,
    /// The stepper's own `self_images` before the cell changed it (restored when it moves).
    self_images0: bool,
    /// Where a moving cell leaves its receiver and stepper (MPI).
    pub pool: Option<Arc<Pool<D, T::Rx>>>,
    /// Late rebuilds for the skin test too (`LateRebuild::All`): the early report carries the
    /// test predicted for the next drift (otherwise the coordinator would not read it).
    pub late_skin: bool,
    /// The run's probes (a candidate for each is reported when a command asks).
    pub probes: Arc<Vec<ProbeSpec<D>>>,
    /// The combining tree of commands, reports and rebuild rounds.
    pub tree: Tree,
    /// Pipelined time step (the stepper's `pipelined_dt`): an early report after the drift,
    /// and a plain step can be redone as a rebuild step.
    pipelined: bool,
    /// Pipelined: the state before the last plain step, kept until the next command says
    /// whether that step stands.
    saved: Option<Saved<D>>,
    /// The last step's command (what a redo takes again).
    last_cmd: Option<StepCommand<D>>,
    /// The last step ended with a late rebuild: this step sends full halos after its drift.
    full_due: bool,
    /// The last late rebuild's smoothing lengths ended above the bound its links were drawn
    /// for: this step's list counts as stale.
    h_short: bool,
    /// How the cell orders pair passes and halo exchanges.
    pub exchange: ExchangeStrategy,
    /// The communication-overlap books of the step being reported.
    overlap: OverlapBooks,
    /// An exchange in flight: when the cell's sends of it were done (on the cell's clock).
    in_flight: Option<f64>,
    /// The own-pair work done while that exchange was in flight (start, end).
    own_span: Option<(f64, f64)>,
}

impl<const D: usize, T> Cell<D, T>
where
    T: Transport<D>,
{
    #[allow(clippy::too_many_arguments)]
    pub fn new(
        id: usize,
        n_cells: usize,
        p: Particles<D>,
        mut stepper: BoxedStepper<D>,
        generator: Vector<D>,
        transport: Arc<T>,
        rx: T::Rx,
        epoch: Instant,
        trace_steps: u64,
    ) -> Self {
        let domain = *stepper.domain();
        let self_images0 = stepper.self_images();
        let rank = transport.rank_of(id);
        // cells keep unwrapped frames; periodic images arrive as halo particles
        stepper.domain_mut().periodic = [false; D];
        stepper.set_self_images(false);
        // every cell takes the skin test's reference velocity from the rebuild commands
        stepper.set_frame_from_particles(false);
        stepper.invalidate();
        let clock = transport.virtual_clocks().map(|c| ActorClock::new(c, id));
        let pipelined = stepper.config().pipelined_dt;
        Cell {
            pipelined,
            saved: None,
            last_cmd: None,
            full_due: false,
            h_short: false,
            late_skin: false,
            exchange: ExchangeStrategy::InnerFirst,
            overlap: OverlapBooks::default(),
            in_flight: None,
            own_span: None,
            id,
            coordinator: n_cells,
            writer: n_cells + 1,
            p,
            stepper,
            domain,
            generator,
            links: Vec::new(),
            send_idx: Vec::new(),
            halos: Vec::new(),
            halo_pairs: Vec::new(),
            transport,
            rx,
            pending: Vec::new(),
            time: 0.0,
            epoch,
            trace_steps,
            trace: Vec::new(),
            step: 0,
            compute_s: 0.0,
            wait_s: 0.0,
            exchange_s: 0.0,
            rank,
            self_images0,
            pool: None,
            probes: Arc::new(Vec::new()),
            tree: Tree::new(n_cells, 0),
            clock,
            booked_to: 0.0,
            // set when the actor starts
            last_report: Stamp { wall: epoch, vt: 0.0 },
        }
    }

    /// A cell adopted from another rank: its actor starts again from the moved state, with
    /// the step it was about to take waiting in its stash.
    #[allow(clippy::too_many_arguments)]
    pub fn adopt(
        a: Adoption<D>,
        n_cells: usize,
        stepper: BoxedStepper<D>,
        transport: Arc<T>,
        rx: T::Rx,
        epoch: Instant,
        trace_steps: u64,
        pool: Arc<Pool<D, T::Rx>>,
    ) -> Self {
        let p = a.particles.to_particles(a.gradients);
        let mut cell = Cell::new(
            a.cell,
            n_cells,
            p,
            stepper,
            a.generator,
            transport,
            rx,
            epoch,
            trace_steps,
        );
        cell.time = a.time;
        cell.rank = cell.transport.local_rank();
        cell.stepper.stats_mut().rebuilds = a.rebuilds;
        cell.stepper.stats_mut().steps = a.steps;
        cell.stepper.set_failures(a.failures);
        cell.stepper.stats_mut().energy_floored = a.energy_floored;
        cell.stepper.stats_mut().wall_work = a.wall_work;
        cell.pool = Some(pool);
        cell.pending.push(Envelope {
            from: n_cells,
            sent: Instant::now(),
            deliver_at: None,
            msg: Message::Step(a.command),
            arrival_vt: None,
        });
        cell
    }

    /// What the cell carries to its next step besides its particles.
    fn lists(&self) -> CellLists<D> {
        CellLists {
            build: self.stepper.build_state(),
            links: self.links.clone(),
            send_idx: self.send_idx.clone(),
            halos: self.halos.clone(),
            halo_pairs: self.halo_pairs.clone(),
            full_due: self.full_due,
            h_short: self.h_short,
        }
    }

    /// Continues from `lists` (a checkpoint's, taken with the particles this cell holds):
    /// its own pair list is made again from the build's reference state, its halos and their
    /// pairs are the stored ones, so the next step needs no rebuild.
    pub fn restore_lists(&mut self, lists: CellLists<D>) -> Result<(), PhysicsError> {
        // the counters start afresh, as on any resume (the run's totals carry the work, the
        // failures and the floored steps so far)
        let (stats, failures) = (*self.stepper.stats(), self.stepper.failures());
        self.stepper.restore(&self.p, &lists.build)?;
        let built = *self.stepper.stats();
        *self.stepper.stats_mut() = csph_physics::stepper::StepperStats {
            pairs: built.pairs,
            halo_pairs: built.halo_pairs,
            ..stats
        };
        self.stepper.set_failures(failures);
        self.links = lists.links;
        self.send_idx = lists.send_idx;
        self.halos = lists.halos;
        self.halo_pairs = lists.halo_pairs;
        self.full_due = lists.full_due;
        self.h_short = lists.h_short;
        if let Some(c) = &self.clock {
            let halo: usize = self.halos.iter().map(|h| h.len()).sum();
            c.clocks().note_halo(self.id, self.p.len(), halo);
        }
        Ok(())
    }

    /// A failure of this cell at its current step.
    fn fail(&self, kind: FailureKind) -> StepFailure {
        StepFailure::new(self.step, self.id, kind)
    }

    /// A physics phase that failed at the current step.
    fn phys(&self, phase: &'static str, error: PhysicsError) -> StepFailure {
        self.fail(FailureKind::Physics { phase, error })
    }

    /// Runs until the coordinator says stop. Errors are reported to the coordinator and
    /// returned.
    pub async fn run(mut self) -> Result<(), StepFailure> {
        if let Some(c) = self.clock.as_mut() {
            c.resume();
        }
        let res = self.run_inner().await;
        match res {
            Err(e) => {
                let _ = self
                    .transport
                    .send(self.id, self.coordinator, Message::Failed(e.to_string()));
                Err(e)
            }
            Ok(Exit::Done) => Ok(()),
            // leave the receiver and a clean stepper for a later return to this rank
            Ok(Exit::Moved) => self.leave_in_pool(),
        }
    }

    /// The mailbox loop: one command after another (a redo of the last step first where it
    /// says so; frames to the writer; a move to another rank), until a stop or a move.
    async fn run_inner(&mut self) -> Result<Exit, StepFailure> {
        self.last_report = self.stamp();
        loop {
            let t0 = self.stamp();
            let mut env = self.collect(1, |m| matches!(m, Message::Step(_))).await?;
            let Some(Envelope {
                msg: Message::Step(cmd),
                sent,
                ..
            }) = env.pop()
            else {
                return Err(self.fail(FailureKind::Unexpected("a step command")));
            };
            let latency = (Instant::now() - sent).as_secs_f64();
            self.step = cmd.step;
            self.book("await command", Cat::Wait, t0);
            if cmd.placement.is_none() {
                // down the tree (a re-placing command reaches every cell directly)
                let t = self.stamp();
                for child in self.tree.children(self.id) {
                    self.send(child, Message::Step(cmd.clone()))?;
                }
                self.book("forward command", Cat::Exchange, t);
            }
            match cmd.redo.clone() {
                Some(gens) => self.redo_last(gens).await?,
                // the last step stands
                None => self.saved = None,
            }
            self.step = cmd.step;
            if let Some(k) = cmd.snapshot {
                self.send_frame(FramePurpose::Snapshot(k))?;
            }
            if cmd.checkpoint {
                self.send_frame(FramePurpose::Checkpoint)?;
            }
            if cmd.stop {
                self.send_frame(FramePurpose::Final)?;
                let trace = std::mem::take(&mut self.trace);
                self.send(self.writer, Message::Trace(trace))?;
                return Ok(Exit::Done);
            }
            if let Some(pl) = &cmd.placement {
                let to_rank = pl.get(self.id).map(|&r| r as usize).unwrap_or(self.rank);
                if self.transport.moves_actors() {
                    self.transport.apply_placement(cmd.step, pl);
                    if to_rank != self.rank {
                        self.move_away(&cmd)?;
                        return Ok(Exit::Moved);
                    }
                } else if to_rank != self.rank {
                    self.move_emulated(&cmd, to_rank)?;
                }
            }
            self.take_step(cmd, false, latency).await?;
        }
    }

    /// The cell's particles to the writer, for a snapshot, a checkpoint (with its lists) or
    /// the final state.
    fn send_frame(&mut self, purpose: FramePurpose) -> Result<(), StepFailure> {
        let t = self.stamp();
        let frame = Frame {
            purpose,
            time: self.time,
            step: self.step.saturating_sub(1),
            particles: ParticleBatch::of(&self.p),
            rebuilds: self.stepper.stats().rebuilds,
            lists: (purpose == FramePurpose::Checkpoint).then(|| Box::new(self.lists())),
        };
        self.send(self.writer, Message::Frame(Box::new(frame)))?;
        self.book("frame to writer", Cat::Exchange, t);
        Ok(())
    }
}
