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

use std::collections::BTreeMap;
use std::sync::Arc;
use std::time::Instant;

use csph_physics::Vector;
use csph_physics::boundary::Domain;
use csph_physics::cell_stepper::BoxedStepper;
use csph_physics::diagnostics::Totals;
use csph_physics::halo::Halo;
use csph_physics::stepper::FRAMES_ALL;
use csph_physics::store::Particles;

use crate::emulate::ActorClock;
use crate::geometry::{GeneratorGrid, Link, LinkNeed, Target, link_needs};
use crate::message::{
    Adoption, EarlyReport, Frame, FramePurpose, GeometryReport, HaloGradients, HaloState, Message, ParticleBatch,
    StepCommand, StepReport, Topology, TraceEvent,
};
use crate::probe::{ProbeSample, ProbeSpec, best_sample};
use crate::transport::{Envelope, Receiver, Transport, encoded_len};
use crate::tree::Tree;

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

/// Where a phase's time is booked.
#[derive(Clone, Copy, PartialEq, Eq)]
enum Cat {
    Compute,
    Wait,
    Exchange,
}

/// When a phase started: wall clock, and the virtual clock when emulating.
#[derive(Clone, Copy)]
struct Stamp {
    wall: Instant,
    vt: f64,
}

impl Cat {
    fn name(self) -> &'static str {
        match self {
            Cat::Compute => "compute",
            Cat::Wait => "wait",
            Cat::Exchange => "exchange",
        }
    }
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
}

/// A rebuild's geometry between its report and its links.
struct Drawn<const D: usize> {
    grid: GeneratorGrid<D>,
    /// The band hint the link needs were drawn for.
    hint: Option<f64>,
    /// For the hint: each particle's new cell, and the links this cell needs.
    drawn: Option<(Vec<Target<D>>, Vec<LinkNeed<D>>)>,
    /// The smoothing length this cell reports.
    h_max: f64,
}

/// What [`Cell::depart`] did before the links came: how many particles stayed, and each way
/// out (a particle taking it, its cell and image offset), which must be on a link.
struct Departure<const D: usize> {
    n_kept: usize,
    moves: Vec<(usize, usize, Vector<D>)>,
}

/// A cell's state before a plain step of a pipelined run.
struct Saved<const D: usize> {
    p: Particles<D>,
    steps: u64,
    failures: u64,
    energy_floored: u64,
}

/// Marks the messages of a redone step, so that none can be taken for the first attempt's.
const REDO_TAG: u64 = 1 << 62;

/// Margin of a late rebuild's smoothing-length bound over its prediction a step ahead. The
/// prediction uses the last force pass's rates, the step ends with new ones: at a wall the
/// jet's largest h ended up to 0.3 % above it. A cell that ends above the bound declares its
/// next step stale (a redo), so the margin buys fewer redos, not correctness; it widens the
/// halo bands by the same fraction of the margin's h.
const LATE_H_MARGIN: f64 = 1.02;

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

    /// The start of an interval. On virtual clocks it is the last charge (the end of the
    /// last interval, or a send since): the instructions in between are booked with this
    /// interval (see [`Self::book`]), and reading the thread's CPU clock here as well would
    /// cost a system call per interval (≈ 1 µs, the emulator's own cost, not the run's).
    /// Before any wait the clock is charged ([`Self::collect`]), so no other actor's CPU time
    /// on this thread is ever booked here.
    fn stamp(&mut self) -> Stamp {
        let vt = match self.clock.as_ref() {
            Some(c) => c.now(),
            None => 0.0,
        };
        Stamp {
            wall: Instant::now(),
            vt,
        }
    }

    fn book(&mut self, name: &'static str, cat: Cat, start: Stamp) {
        let (ts_us, dur, booked) = match self.clock.as_mut() {
            Some(c) => {
                if cat != Cat::Wait {
                    c.charge();
                }
                let core_wait = c.take_core_wait();
                self.wait_s += core_wait;
                // the few instructions between the last interval and this one (and a send
                // made outside any interval) are booked with this interval, so that the
                // books add up to the clock's advance exactly
                let now = c.now();
                let booked = (now - self.booked_to.min(start.vt) - core_wait).max(0.0);
                self.booked_to = now;
                (start.vt * 1e6, (now - start.vt - core_wait).max(0.0), booked)
            }
            None => {
                let dur = (Instant::now() - start.wall).as_secs_f64();
                ((start.wall - self.epoch).as_secs_f64() * 1e6, dur, dur)
            }
        };
        match cat {
            Cat::Compute => self.compute_s += booked,
            Cat::Wait => self.wait_s += booked,
            Cat::Exchange => self.exchange_s += booked,
        }
        if self.step < self.trace_steps {
            self.trace.push(TraceEvent {
                name: name.into(),
                cat: cat.name().into(),
                ts_us,
                dur_us: dur * 1e6,
                step: self.step,
            });
        }
    }

    fn send(&mut self, to: usize, msg: Message<D>) -> Result<(), String> {
        if let Some(c) = self.clock.as_mut() {
            // the message leaves after the packing done so far
            c.charge();
        }
        self.transport
            .send(self.id, to, msg)
            .map_err(|e| format!("cell {}: {e}", self.id))
    }

    /// Waits for `count` messages accepted by `want`, stashing others; an abort ends the wait.
    async fn collect(&mut self, count: usize, want: impl Fn(&Message<D>) -> bool) -> Result<Vec<Envelope<D>>, String> {
        let mut got = Vec::with_capacity(count);
        let mut k = 0;
        while k < self.pending.len() && got.len() < count {
            if want(&self.pending[k].msg) {
                got.push(self.pending.remove(k));
            } else {
                k += 1;
            }
        }
        if got.len() < count
            && let Some(c) = self.clock.as_mut()
        {
            // this cell's CPU time up to the wait is its own; other actors run during it
            c.charge();
        }
        while got.len() < count {
            let env = self.rx.recv().await;
            if let Some(c) = self.clock.as_mut() {
                c.resume();
            }
            let env = env.ok_or_else(|| format!("cell {}: every sender has stopped", self.id))?;
            if let Message::Abort(why) = &env.msg {
                return Err(format!("cell {} stopped: {why}", self.id));
            }
            if want(&env.msg) {
                got.push(env);
            } else {
                self.pending.push(env);
            }
        }
        if let Some(c) = self.clock.as_mut() {
            for e in &got {
                c.arrive(e.arrival_vt.unwrap_or(0.0));
            }
        }
        Ok(got)
    }

    /// One message accepted by `want` from each of this cell's children in the tree (none
    /// for a leaf); the wait, from `start` (or now), is booked as `name`.
    async fn gather_children(
        &mut self,
        name: &'static str,
        start: Option<Stamp>,
        want: impl Fn(&Message<D>) -> bool,
    ) -> Result<Vec<Message<D>>, String> {
        let kids = self.tree.children(self.id).len();
        if kids == 0 {
            return Ok(Vec::new());
        }
        let t = match start {
            Some(t) => t,
            None => self.stamp(),
        };
        let got = self.collect(kids, want).await?;
        self.book(name, Cat::Wait, t);
        Ok(got.into_iter().map(|e| e.msg).collect())
    }

    /// Runs until the coordinator says stop. Errors are reported to the coordinator and
    /// returned.
    pub async fn run(mut self) -> Result<(), String> {
        if let Some(c) = self.clock.as_mut() {
            c.resume();
        }
        let res = self.run_inner().await;
        match res {
            Err(e) => {
                let _ = self
                    .transport
                    .send(self.id, self.coordinator, Message::Failed(e.clone()));
                Err(e)
            }
            Ok(Exit::Done) => Ok(()),
            Ok(Exit::Moved) => {
                // leave the receiver and a clean stepper for a later return to this rank
                let Cell {
                    id,
                    rx,
                    mut stepper,
                    domain,
                    self_images0,
                    pool,
                    ..
                } = self;
                *stepper.domain_mut() = domain;
                stepper.set_self_images(self_images0);
                stepper.set_frame_from_particles(true);
                stepper.invalidate();
                let pool = pool.ok_or_else(|| format!("cell {id}: moved without a pool"))?;
                if let (Ok(mut r), Ok(mut s)) = (pool.receivers.lock(), pool.steppers.lock()) {
                    r[id] = Some(rx);
                    s[id] = Some(stepper);
                }
                Ok(())
            }
        }
    }

    /// The cell's whole state, about to take `command`, as it moves to another rank.
    fn adoption(&self, command: StepCommand<D>) -> Adoption<D> {
        Adoption {
            cell: self.id,
            time: self.time,
            generator: self.generator,
            rebuilds: self.stepper.stats().rebuilds,
            steps: self.stepper.stats().steps,
            failures: self.stepper.failures(),
            energy_floored: self.stepper.stats().energy_floored,
            gradients: self.p.grad.is_some(),
            particles: ParticleBatch::of(&self.p),
            command,
        }
    }

    /// Hands the cell to its new rank (MPI): the whole state and the step it is about to
    /// take go to the new rank's host, its timeline so far to the writer.
    fn move_away(&mut self, cmd: &StepCommand<D>) -> Result<(), String> {
        if !self.pending.is_empty() {
            return Err(format!(
                "step {}, cell {}: {} messages pending when moving to another rank",
                cmd.step,
                self.id,
                self.pending.len()
            ));
        }
        let mut command = cmd.clone();
        command.snapshot = None;
        command.checkpoint = false;
        // any redo of the last step was done here
        command.redo = None;
        let a = self.adoption(command);
        let trace = std::mem::take(&mut self.trace);
        if !trace.is_empty() {
            self.send(self.writer, Message::Trace(trace))?;
        }
        // routed by the new placement: to the host of the new rank
        self.send(self.id, Message::Adopt(Box::new(a)))
    }

    /// An emulated move: the cell stays in this process; its state crosses the emulated
    /// network and its clock goes on at its new rank.
    fn move_emulated(&mut self, cmd: &StepCommand<D>, to_rank: usize) -> Result<(), String> {
        let t = self.stamp();
        let msg = Message::Adopt(Box::new(self.adoption(cmd.clone())));
        let bytes = encoded_len(&msg).map_err(|e| format!("cell {}: {e}", self.id))?;
        if let Some(c) = self.clock.as_mut() {
            c.charge();
            c.clocks().charge_move(self.id, self.rank, bytes);
        }
        self.rank = to_rank;
        self.book("move to another rank", Cat::Exchange, t);
        Ok(())
    }

    async fn run_inner(&mut self) -> Result<Exit, String> {
        let mut last_report = self.stamp();
        loop {
            let t0 = self.stamp();
            let mut env = self.collect(1, |m| matches!(m, Message::Step(_))).await?;
            let Some(Envelope {
                msg: Message::Step(cmd),
                sent,
                ..
            }) = env.pop()
            else {
                return Err(format!("cell {}: expected a step command", self.id));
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
                Some(gens) => self.redo_last(gens, &mut last_report).await?,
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
            self.take_step(cmd, false, latency, &mut last_report).await?;
        }
    }

    /// The last step again, as a rebuild step on `gens`, from the state saved before it
    /// (pipelined time step: its pair list was stale somewhere after the drift).
    async fn redo_last(&mut self, gens: Vec<Vector<D>>, last_report: &mut Stamp) -> Result<(), String> {
        let t = self.stamp();
        let (Some(saved), Some(mut cmd)) = (self.saved.take(), self.last_cmd.take()) else {
            return Err(format!(
                "step {}, cell {}: asked to redo a step whose state was not kept",
                self.step, self.id
            ));
        };
        self.p = saved.p;
        self.stepper.stats_mut().steps = saved.steps;
        self.stepper.set_failures(saved.failures);
        self.stepper.stats_mut().energy_floored = saved.energy_floored;
        self.stepper.invalidate();
        self.time -= cmd.dt;
        // whatever the step did at its end (a late rebuild) is undone with it
        self.full_due = false;
        self.h_short = false;
        self.book("restore for redo", Cat::Compute, t);
        cmd.rebuild = true;
        cmd.late = false;
        cmd.generators = Some(gens);
        cmd.snapshot = None;
        cmd.checkpoint = false;
        cmd.placement = None;
        cmd.redo = None;
        self.step = cmd.step;
        self.take_step(cmd, true, 0.0, last_report).await
    }

    /// Takes the step `cmd` (again when `redo`) and reports its end up the tree.
    async fn take_step(
        &mut self,
        cmd: StepCommand<D>,
        redo: bool,
        latency: f64,
        last_report: &mut Stamp,
    ) -> Result<(), String> {
        let flow = self.step_once(&cmd, redo).await?;
        let t1 = self.stamp();
        // pipelined: the next step was decided from the early report
        let early = self.pipelined && cmd.step > 0;
        let (dt, rebuild) = if early {
            (f64::INFINITY, 0)
        } else {
            let (dt, _) = self.stepper.max_dt(&self.p);
            let failing = if self.p.is_empty() {
                0
            } else {
                self.stepper.rebuild_frames_within(&self.p, dt)
            };
            (dt, failing)
        };
        let totals = cmd.want_totals.then(|| Totals {
            energy_floored: self.stepper.stats().energy_floored,
            ..Totals::of(&self.p, self.stepper.walls())
        });
        let probes: Vec<Option<ProbeSample>> = if cmd.probe {
            self.probes
                .iter()
                .map(|s| best_sample(s, &self.p, &self.domain))
                .collect()
        } else {
            Vec::new()
        };
        let radius = if self.p.is_empty() {
            0.0
        } else {
            let g = self.generator;
            (self.p.x.iter().map(|x| (x - g).norm_squared()).sum::<f64>() / self.p.len() as f64).sqrt()
        };
        self.book("dt, skin test, totals, probes", Cat::Compute, t1);
        let now = self.stamp();
        let total_s = match self.clock {
            // what the books of this report cover
            Some(_) => self.booked_to - last_report.vt,
            None => (now.wall - last_report.wall).as_secs_f64(),
        };
        let report = StepReport {
            cell: self.id as u32,
            step: cmd.step,
            dt,
            rebuild,
            totals,
            n: self.p.len(),
            radius,
            h_max: self.p.h.iter().cloned().fold(0.0, f64::max),
            v_range: csph_physics::stepper::velocity_range(&self.p.v),
            flow,
            compute_s: self.compute_s,
            wait_s: self.wait_s,
            exchange_s: self.exchange_s,
            own_pairs: self.stepper.pairs().len() as u64,
            halo_pairs: self.halo_pairs.iter().map(|h| h.len() as u64).sum(),
            total_s,
            command_latency_s: latency,
            probes,
        };
        *last_report = Stamp {
            vt: self.booked_to,
            ..now
        };
        (self.compute_s, self.wait_s, self.exchange_s) = (0.0, 0.0, 0.0);
        // the subtree's reports, merging and sending belong to the next report's books
        let step = cmd.step;
        let mut batch = vec![report];
        let kids = self.tree.children(self.id);
        let mut t = now;
        if !kids.is_empty() {
            let got = self
                .gather_children(
                    "await subtree reports",
                    Some(now),
                    |m| matches!(m, Message::Reports(r) if r.first().is_some_and(|r| r.step == step)),
                )
                .await?;
            t = self.stamp();
            for msg in got {
                if let Message::Reports(v) = msg {
                    batch.extend(v);
                }
            }
        }
        self.send(self.tree.parent(self.id), Message::Reports(batch))?;
        self.book("report up the tree", Cat::Exchange, t);
        if cmd.step > 0 {
            self.time += cmd.dt;
        }
        self.last_cmd = Some(cmd);
        Ok(())
    }

    fn send_frame(&mut self, purpose: FramePurpose) -> Result<(), String> {
        let t = self.stamp();
        let frame = Frame {
            purpose,
            time: self.time,
            step: self.step.saturating_sub(1),
            particles: ParticleBatch::of(&self.p),
            rebuilds: self.stepper.stats().rebuilds,
        };
        self.send(self.writer, Message::Frame(Box::new(frame)))?;
        self.book("frame to writer", Cat::Exchange, t);
        Ok(())
    }

    fn phys(&self, what: &str, e: impl std::fmt::Display) -> String {
        format!("step {}, cell {}: {what}: {e}", self.step, self.id)
    }

    /// One step; returns the matter's mass-weighted displacement.
    async fn step_once(&mut self, cmd: &StepCommand<D>, redo: bool) -> Result<Vector<D>, String> {
        if let Some(f) = injected_fault()
            && !f.stale
            && f.cell == self.id
            && f.step == cmd.step
        {
            if f.die {
                eprintln!(
                    "cell {}: injected fault: the process dies at step {}",
                    self.id, cmd.step
                );
                std::process::exit(9);
            }
            return Err(format!("step {}, cell {}: injected fault", cmd.step, self.id));
        }
        let initial = cmd.step == 0;
        let dt = cmd.dt;
        // the step's messages; a redo's cannot be mistaken for the first attempt's
        let tag = if redo { cmd.step | REDO_TAG } else { cmd.step };
        // a late rebuild at this step's end (never in a redo, which rebuilds early)
        let late = cmd.late && self.pipelined && !initial && !redo;
        // the skin test's reference velocity from this rebuild on (the same in every cell)
        if (cmd.rebuild || late)
            && let Some(v) = cmd.frame_velocity
        {
            self.stepper.set_frame_velocity(v);
        }
        let mut flow = Vector::<D>::zeros();
        if self.pipelined && !initial && !cmd.rebuild {
            let t = self.stamp();
            self.saved = Some(Saved {
                p: self.p.clone(),
                steps: self.stepper.stats().steps,
                failures: self.stepper.failures(),
                energy_floored: self.stepper.stats().energy_floored,
            });
            self.book("keep state for a redo", Cat::Compute, t);
        }
        let t = self.stamp();
        if !initial {
            self.stepper.kick_drift(&mut self.p, dt);
            let (vh, _, _) = self.stepper.half_step();
            let (mut mv, mut m) = (Vector::<D>::zeros(), 0.0);
            for (v, &mi) in vh.iter().zip(&self.p.m) {
                mv += v * mi;
                m += mi;
            }
            if m > 0.0 {
                flow = mv * (dt / m);
            }
        }
        self.stepper
            .update_state(&mut self.p)
            .map_err(|e| self.phys("state", e))?;
        self.book("kick-drift, state", Cat::Compute, t);
        // the pipelined early report: a rebuild step's before its rounds; a plain step's after
        // its halos have left, so the neighbours get them first and the dt and skin tests run
        // while the halos travel (the report is wanted only for the next step's command)
        let report_early = self.pipelined && !initial && !redo;
        if report_early && cmd.rebuild {
            self.early_report(cmd)?;
        }

        // full halos: a rebuild's now, or those a late rebuild chose at the last step's end
        let full = cmd.rebuild || self.full_due;
        if cmd.rebuild {
            self.full_due = false;
            let gens = self.take_generators(cmd)?;
            self.rebuild_phase(tag, gens, cmd.band_hint).await?;
        } else if self.full_due {
            self.full_due = false;
            self.send_full_halos(tag)?;
        } else {
            let t = self.stamp();
            for l in 0..self.links.len() {
                let shift = self.links[l].shift(&self.domain);
                let idx = &self.send_idx[l];
                let p = &self.p;
                // one exact allocation per column (no growth, no per-particle branch)
                let col = |f: &[f64]| -> Vec<f64> { idx.iter().map(|&i| f[i as usize]).collect() };
                let mut st = HaloState::<D> {
                    x: idx.iter().map(|&i| p.x[i as usize] - shift).collect(),
                    v: idx.iter().map(|&i| p.v[i as usize]).collect(),
                    rho: col(&p.rho),
                    p: col(&p.p),
                    c: col(&p.c),
                    h: col(&p.h),
                    ..Default::default()
                };
                if let Some(sf) = p.solid.as_ref() {
                    st.s = idx
                        .iter()
                        .map(|&i| csph_physics::strength::in_plane_block::<D>(&sf.s[i as usize]))
                        .collect();
                    st.failed = idx.iter().map(|&i| sf.failed[i as usize]).collect();
                    if let Some(k) = sf.kernel_tensors() {
                        st.kernel_h = idx.iter().map(|&i| k[i as usize]).collect();
                    }
                }
                let msg = Message::HaloState {
                    step: tag,
                    offset: self.links[l].offset,
                    state: st,
                };
                self.deliver(self.links[l].peer, msg)?;
            }
            self.book("send halo state", Cat::Exchange, t);
        }
        if report_early && !cmd.rebuild {
            self.early_report(cmd)?;
        }
        // a late rebuild's geometry leaves now (the positions are the step's final ones), so
        // its links round runs during the force pass; the smoothing lengths are bounded by
        // their prediction a step ahead (checked at the end). (A pipelined run's tree is
        // flat: no cell waits here for children.)
        let mut late_drawn = None;
        if late {
            let gens = self.take_generators(cmd)?;
            let h_bound = LATE_H_MARGIN * self.stepper.h_max_within(&self.p, dt);
            let mut d = self.draw_geometry(gens, cmd.band_hint, h_bound);
            self.report_geometry(&mut d).await?;
            late_drawn = Some(d);
        }
        let has = !self.p.is_empty();
        if self.stepper.needs_prepass() {
            let t = self.stamp();
            if has {
                self.stepper.gradients_local(&mut self.p);
            }
            self.book("gradients, own pairs", Cat::Compute, t);
            self.receive_halos(tag, full).await?;
            let t = self.stamp();
            if has {
                for l in 0..self.links.len() {
                    self.stepper
                        .gradients_external(&mut self.p, &self.halos[l], &self.halo_pairs[l]);
                }
            }
            if has {
                self.stepper.finish_gradients(&mut self.p);
            }
            self.book("gradients, halo pairs", Cat::Compute, t);
            let t = self.stamp();
            for l in 0..self.links.len() {
                let idx = &self.send_idx[l];
                let mut g = HaloGradients::<D>::default();
                if let Some(src) = self.p.grad.as_ref() {
                    g.rho = idx.iter().map(|&i| src.rho[i as usize]).collect();
                    g.p = idx.iter().map(|&i| src.p[i as usize]).collect();
                    g.v = idx.iter().map(|&i| src.v[i as usize]).collect();
                }
                if let Some(src) = self.p.kcorr.as_ref() {
                    g.kcorr = idx.iter().map(|&i| src[i as usize]).collect();
                }
                if let Some(sf) = self.p.solid.as_ref()
                    && sf.f_def.len() == self.p.len()
                {
                    g.f_def = idx.iter().map(|&i| sf.f_def[i as usize]).collect();
                }
                let msg = Message::HaloGrad {
                    step: tag,
                    offset: self.links[l].offset,
                    grad: g,
                };
                self.deliver(self.links[l].peer, msg)?;
            }
            self.book("send halo gradients", Cat::Exchange, t);
            let t = self.stamp();
            if has {
                self.stepper.forces_local(&mut self.p);
            }
            self.book("forces, own pairs", Cat::Compute, t);
            self.receive_gradients(tag).await?;
        } else {
            let t = self.stamp();
            if has {
                self.stepper.forces_local(&mut self.p);
            }
            self.book("forces, own pairs", Cat::Compute, t);
            self.receive_halos(tag, full).await?;
        }
        let t = self.stamp();
        if has {
            for l in 0..self.links.len() {
                self.stepper
                    .forces_external(&mut self.p, &self.halos[l], &self.halo_pairs[l]);
            }
            self.stepper.finish_forces(&mut self.p);
        }
        if !initial {
            self.stepper.kick(&mut self.p, dt);
            self.stepper
                .update_state(&mut self.p)
                .map_err(|e| self.phys("state after kick", e))?;
            self.stepper.stats_mut().steps += 1;
        }
        self.book("forces, halo pairs; kick", Cat::Compute, t);
        if let Some(d) = late_drawn {
            self.receive_links(tag, d, true).await?;
            self.full_due = true;
        }
        Ok(flow)
    }

    /// The generators of a (late) rebuild command; this cell's becomes its generator.
    fn take_generators<'c>(&mut self, cmd: &'c StepCommand<D>) -> Result<&'c [Vector<D>], String> {
        let gens = cmd
            .generators
            .as_deref()
            .filter(|g| g.len() > self.id)
            .ok_or_else(|| format!("step {}, cell {}: a rebuild without generators", cmd.step, self.id))?;
        self.generator = gens[self.id];
        Ok(gens)
    }

    /// Pipelined time step: right after the drift and state phase, the next step's candidate
    /// (from the predicted state and the previous force pass's rates), the look-ahead skin
    /// test for it, and whether this step's pair list is already stale, to the coordinator.
    fn early_report(&mut self, cmd: &StepCommand<D>) -> Result<(), String> {
        let t = self.stamp();
        let has = !self.p.is_empty();
        let (dt, _) = self.stepper.max_dt(&self.p);
        // a list built now (a rebuild step's) or at this step's end (a late rebuild's, from
        // the same positions): only the steps after this one count (masks of the skin-test
        // frames that fail here, one and two steps ahead; an empty cell fails none)
        let fresh = cmd.rebuild || cmd.late;
        let rebuild = match (has, fresh) {
            (false, _) => 0,
            (true, true) => self.stepper.rebuild_frames_within_fresh(&self.p, dt),
            (true, false) => self.stepper.rebuild_frames_within(&self.p, dt),
        };
        let rebuild2 = if has && self.late_skin {
            self.stepper.rebuild_frames_two_ahead(&self.p, dt, fresh)
        } else {
            0
        };
        let injected = injected_fault().is_some_and(|f| f.stale && f.cell == self.id && f.step == cmd.step);
        let h_short = std::mem::take(&mut self.h_short);
        let stale = if cmd.rebuild {
            0
        } else if injected || h_short {
            FRAMES_ALL
        } else if has {
            self.stepper.stale_frames(&self.p)
        } else {
            0
        };
        let report = EarlyReport {
            cell: self.id as u32,
            step: cmd.step,
            dt,
            rebuild,
            rebuild2,
            stale,
        };
        self.book("dt, skin tests (pipelined)", Cat::Compute, t);
        let t = self.stamp();
        self.send(self.coordinator, Message::Early(report))?;
        self.book("early report", Cat::Exchange, t);
        Ok(())
    }

    /// Sends a cell-to-cell message; to itself it goes straight to the stash.
    fn deliver(&mut self, to: usize, msg: Message<D>) -> Result<(), String> {
        if to == self.id {
            let arrival_vt = self.clock.as_mut().map(|c| {
                c.charge();
                c.now()
            });
            self.pending.push(Envelope {
                from: self.id,
                sent: Instant::now(),
                deliver_at: None,
                msg,
                arrival_vt,
            });
            Ok(())
        } else {
            self.send(to, msg)
        }
    }

    fn link_of(&self, from: usize, offset: &Vector<D>) -> Option<usize> {
        self.links.iter().position(|l| l.peer == from && l.offset == -offset)
    }

    async fn receive_halos(&mut self, step: u64, full: bool) -> Result<(), String> {
        let t = self.stamp();
        let n = self.links.len();
        let got = self
            .collect(n, |m| match m {
                Message::HaloFull { step: s, .. } => full && *s == step,
                Message::HaloState { step: s, .. } => !full && *s == step,
                _ => false,
            })
            .await?;
        self.book("await halos", Cat::Wait, t);
        let t = self.stamp();
        for env in got {
            match env.msg {
                Message::HaloFull { offset, halo, .. } => {
                    let l = self
                        .link_of(env.from, &offset)
                        .ok_or_else(|| format!("cell {}: halo from {} on no link", self.id, env.from))?;
                    self.halos[l] = halo;
                }
                Message::HaloState { offset, state, .. } => {
                    let l = self
                        .link_of(env.from, &offset)
                        .ok_or_else(|| format!("cell {}: halo from {} on no link", self.id, env.from))?;
                    let h = &mut self.halos[l];
                    if state.x.len() != h.len() {
                        return Err(format!(
                            "cell {}: halo refresh from {} has {} particles, expected {}",
                            self.id,
                            env.from,
                            state.x.len(),
                            h.len()
                        ));
                    }
                    (h.x, h.v, h.rho, h.p, h.c, h.h) = (state.x, state.v, state.rho, state.p, state.c, state.h);
                    if !state.s.is_empty() {
                        (h.s, h.failed) = (state.s, state.failed);
                    }
                    if !state.kernel_h.is_empty() {
                        h.kernel_h = state.kernel_h;
                    }
                }
                _ => {}
            }
        }
        self.book("unpack halos", Cat::Exchange, t);
        if full {
            let t = self.stamp();
            // A link that carries no halo either way (a migration path only, or a bisector
            // within the global band but beyond the link's own) is dropped until the next
            // rebuild: its two ends see the same two empty lists, so both drop it, and its
            // empty messages and the waits for them go away. The pairs, and their order
            // over the remaining links, are unchanged.
            if (0..n).any(|l| self.send_idx[l].is_empty() && self.halos[l].is_empty()) {
                let keep: Vec<bool> = (0..n)
                    .map(|l| !(self.send_idx[l].is_empty() && self.halos[l].is_empty()))
                    .collect();
                let mut flags = keep.iter();
                self.links.retain(|_| *flags.next().unwrap_or(&true));
                let mut flags = keep.iter();
                self.send_idx.retain(|_| *flags.next().unwrap_or(&true));
                let mut flags = keep.iter();
                self.halos.retain(|_| *flags.next().unwrap_or(&true));
                let mut flags = keep.iter();
                self.halo_pairs.retain(|_| *flags.next().unwrap_or(&true));
            }
            let n = self.links.len();
            if !self.p.is_empty() {
                for l in 0..n {
                    let mut pairs = std::mem::take(&mut self.halo_pairs[l]);
                    self.stepper
                        .halo_pairs(&self.p, &self.halos[l], &mut pairs)
                        .map_err(|e| self.phys("halo pairs", e))?;
                    self.halo_pairs[l] = pairs;
                }
            }
            self.book("halo pair lists", Cat::Compute, t);
            if let Some(c) = &self.clock {
                let halo: usize = self.halos.iter().map(|h| h.len()).sum();
                c.clocks().note_halo(self.id, self.p.len(), halo);
            }
        }
        Ok(())
    }

    async fn receive_gradients(&mut self, step: u64) -> Result<(), String> {
        let t = self.stamp();
        let got = self
            .collect(
                self.links.len(),
                |m| matches!(m, Message::HaloGrad { step: s, .. } if *s == step),
            )
            .await?;
        self.book("await gradient halos", Cat::Wait, t);
        let t = self.stamp();
        for env in got {
            if let Message::HaloGrad { offset, grad, .. } = env.msg {
                let l = self
                    .link_of(env.from, &offset)
                    .ok_or_else(|| format!("cell {}: gradients from {} on no link", self.id, env.from))?;
                let h = &mut self.halos[l];
                let ok = |len: usize| len == 0 || len == h.len();
                if !(ok(grad.rho.len()) && ok(grad.kcorr.len()) && ok(grad.f_def.len())) {
                    return Err(format!(
                        "cell {}: gradient halo from {} has {}/{}/{} entries, expected {}",
                        self.id,
                        env.from,
                        grad.rho.len(),
                        grad.kcorr.len(),
                        grad.f_def.len(),
                        h.len()
                    ));
                }
                (h.grad_rho, h.grad_p, h.grad_v, h.kcorr) = (grad.rho, grad.p, grad.v, grad.kcorr);
                h.f_def = grad.f_def;
            }
        }
        self.book("unpack gradient halos", Cat::Exchange, t);
        Ok(())
    }

    /// An early rebuild (after the drift of step `step`, which tags its messages): the
    /// geometry report, the links, the migration, the pair list, the halo choice and the
    /// full halos, one after another.
    async fn rebuild_phase(&mut self, step: u64, gens: &[Vector<D>], hint: Option<f64>) -> Result<(), String> {
        let h_max = self.p.h.iter().cloned().fold(0.0, f64::max);
        let mut drawn = self.draw_geometry(gens, hint, h_max);
        self.report_geometry(&mut drawn).await?;
        self.receive_links(step, drawn, false).await?;
        self.send_full_halos(step)
    }

    /// The geometry of a rebuild on `gens`: the generator grid and, for the band `hint`,
    /// where each particle goes and the links that takes (before the particles move), so
    /// that most rebuilds need no band round. `h_max` is the smoothing length this cell
    /// reports.
    fn draw_geometry(&mut self, gens: &[Vector<D>], hint: Option<f64>, h_max: f64) -> Drawn<D> {
        let t = self.stamp();
        let grid = GeneratorGrid::new(gens, &self.domain);
        self.book("geometry", Cat::Compute, t);
        let t = self.stamp();
        let drawn = hint.map(|b| link_needs(self.id, &self.p.x, &grid, b));
        self.book("link needs", Cat::Compute, t);
        Drawn {
            grid,
            hint,
            drawn,
            h_max,
        }
    }

    /// Sends the geometry report of this cell's subtree (its own and its children's, which it
    /// awaits) to its parent in the tree.
    async fn report_geometry(&mut self, d: &mut Drawn<D>) -> Result<(), String> {
        let mut h_max = vec![(self.id as u32, d.h_max)];
        let mut hinted = d.hint;
        let mut needs = Vec::new();
        for msg in self
            .gather_children("await subtree h_max", None, |m| matches!(m, Message::Geometry(_)))
            .await?
        {
            if let Message::Geometry(r) = msg {
                h_max.extend(r.h_max);
                if r.hint != d.hint {
                    hinted = None;
                }
                needs.extend(r.needs);
            }
        }
        let mine = d.drawn.as_mut().map(|(_, n)| std::mem::take(n)).unwrap_or_default();
        if hinted.is_some() {
            needs.extend(mine);
        } else {
            needs.clear();
        }
        let parent = self.tree.parent(self.id);
        self.send(
            parent,
            Message::Geometry(GeometryReport {
                h_max,
                hint: hinted,
                needs,
            }),
        )
    }

    /// The rest of a rebuild after the geometry report: the halo band (a second round where
    /// the hint fell short), the new links, the migration of every particle to the cell of
    /// its nearest generator image, the pair list and the halo members per link. `late`: at
    /// the end of a step (the particles carry no half-step values; the smoothing lengths the
    /// links were drawn for are checked against the ones the step ended with).
    ///
    /// Where the hint drew each particle's new cell, the leavers are sent and the particles
    /// that stay sorted and paired *before* the links are awaited: a particle's cell is its
    /// nearest generator image, known from the generators alone. Only the check that every
    /// leaver's cell is linked waits for the links, which also name the cells that send this
    /// one migrants (no batch is sent empty). The round's wait for the last cell's needs is
    /// then spent pairing, and no cell waits for a peer's empty batch.
    async fn receive_links(&mut self, step: u64, d: Drawn<D>, late: bool) -> Result<(), String> {
        let g = self.generator;
        let Drawn { grid, drawn, .. } = d;
        let kids = self.tree.children(self.id);
        let parent = self.tree.parent(self.id);
        let mut targets = Vec::new();
        let mut early = None;
        // the positions every particle had, for the needs of a band round after they left
        let mut all_x = None;
        if let Some((t, _)) = drawn {
            all_x = Some(self.p.x.clone());
            early = Some(self.depart(step, &t, late)?);
        }
        let t = self.stamp();
        let mut got = self
            .collect(1, |m| matches!(m, Message::Band(_) | Message::Topology(_)))
            .await?;
        let all = match got.pop() {
            Some(Envelope {
                msg: Message::Topology(all),
                ..
            }) => {
                self.book("await links", Cat::Wait, t);
                all
            }
            Some(Envelope {
                msg: Message::Band(band),
                ..
            }) => {
                // no hint, or it fell short: the needs again, for the exact band
                self.book("await band", Cat::Wait, t);
                let t = self.stamp();
                for child in kids.clone() {
                    self.send(child, Message::Band(band))?;
                }
                let xs = all_x.as_deref().unwrap_or(&self.p.x);
                let (drawn_targets, mut needs) = link_needs(self.id, xs, &grid, band);
                if early.is_none() {
                    targets = drawn_targets;
                }
                self.book("link needs", Cat::Compute, t);
                for msg in self
                    .gather_children("await subtree needs", None, |m| matches!(m, Message::Needs(_)))
                    .await?
                {
                    if let Message::Needs(v) = msg {
                        needs.extend(v);
                    }
                }
                self.send(parent, Message::Needs(needs))?;
                let t = self.stamp();
                let mut got = self.collect(1, |m| matches!(m, Message::Topology(_))).await?;
                self.book("await links", Cat::Wait, t);
                let Some(Envelope {
                    msg: Message::Topology(all),
                    ..
                }) = got.pop()
                else {
                    return Err(format!("cell {}: expected links", self.id));
                };
                all
            }
            _ => return Err(format!("cell {}: expected the halo band or links", self.id)),
        };
        drop(all_x);
        // keep this cell's links, pass the rest down
        let t = self.stamp();
        let mut mine = None;
        let mut down: Vec<Vec<(u32, Topology<D>)>> = kids.clone().map(|_| Vec::new()).collect();
        for (c, topo) in all {
            if c as usize == self.id {
                mine = Some(topo);
            } else if let Some(child) = self.tree.child_towards(self.id, c as usize) {
                down[child - kids.start].push((c, topo));
            } else {
                return Err(format!(
                    "step {}, cell {}: links of cell {c}, not in its subtree",
                    self.step, self.id
                ));
            }
        }
        for (child, v) in kids.clone().zip(down) {
            self.send(child, Message::Topology(v))?;
        }
        self.book("pass links down", Cat::Exchange, t);
        let mut topo = mine.ok_or_else(|| format!("step {}, cell {}: no links for this cell", self.step, self.id))?;
        if topo.peer_h.len() != topo.links.len() {
            return Err(format!(
                "step {}, cell {}: {} peer smoothing lengths for {} links",
                self.step,
                self.id,
                topo.peer_h.len(),
                topo.links.len()
            ));
        }
        self.links = std::mem::take(&mut topo.links);
        let peer_h = std::mem::take(&mut topo.peer_h);
        let own_h = topo.own_h;
        let n_links = self.links.len();

        // migration: every particle to the cell of its nearest generator image, on a link
        let departed = match early {
            Some(dep) => dep,
            None => self.depart(step, &targets, late)?,
        };
        let t = self.stamp();
        let senders = topo.senders;
        if let Some((i, cell, offset)) = departed
            .moves
            .iter()
            .find(|(_, c, o)| !self.links.iter().any(|l| l.peer == *c && l.offset == *o))
        {
            return Err(format!(
                "step {}, cell {}: particle {i} goes to cell {cell} (image offset {:?}) on no link",
                self.step,
                self.id,
                offset.as_slice()
            ));
        }
        self.book("migrate: send", Cat::Exchange, t);
        let n_kept = departed.n_kept;
        let t = self.stamp();
        let mut got = self
            .collect(
                senders.len(),
                |m| matches!(m, Message::Migrate { step: s, .. } if *s == step),
            )
            .await?;
        self.book("await migrants", Cat::Wait, t);
        let t = self.stamp();
        got.sort_by_key(|e| e.from);
        if !got.iter().map(|e| e.from as u32).eq(senders.iter().copied()) {
            return Err(format!(
                "step {}, cell {}: migrants from cells {:?}, expected from {senders:?}",
                self.step,
                self.id,
                got.iter().map(|e| e.from).collect::<Vec<_>>()
            ));
        }
        let (mut kv, mut kr, mut ke) = self.stepper.take_half_step();
        let mut ks = self.stepper.take_solid_half_step();
        for env in got {
            if let Message::Migrate { batch, .. } = env.msg {
                for k in 0..batch.len() {
                    batch.append_to(k, &mut self.p, Some((&mut kv, &mut kr, &mut ke)));
                    if batch.solid.is_some() {
                        ks.push(batch.s_half_of(k));
                    }
                }
            }
        }
        let keep_solid = self.p.solid.is_some();
        self.stepper.set_half_step(kv, kr, ke);
        if keep_solid {
            self.stepper.set_solid_half_step(ks);
        }
        // the peers chose their halos for this cell assuming at most `own_h`: a late
        // rebuild's bound was predicted at the drift, so a step that ended above it declares
        // the next step's list stale (that step is redone as a rebuild step)
        if late && self.p.h.iter().any(|&h| h > own_h) {
            self.h_short = true;
        }
        self.book("migrate: receive", Cat::Exchange, t);

        let t = self.stamp();
        if !self.p.is_empty() {
            self.stepper
                .rebuild_finish(&mut self.p, n_kept)
                .map_err(|e| self.phys("rebuild", e))?;
        }
        // halo members per link: the particles that can pair with one of the peer's, i.e.
        // within reach · (h_i + the peer's largest h)/2 of the bisector (a pair crosses it)
        self.send_idx = vec![Vec::new(); n_links];
        let half_reach = 0.5 * self.stepper.reach_factor();
        for (l, link) in self.links.iter().enumerate() {
            let d = link.image - g;
            let dist = d.norm();
            let idx = &mut self.send_idx[l];
            if dist > 0.0 {
                let nrm = d / dist;
                let mid = (g + link.image) * 0.5;
                for (i, (x, &h)) in self.p.x.iter().zip(&self.p.h).enumerate() {
                    if (x - mid).dot(&nrm) > -half_reach * (h + peer_h[l]) {
                        idx.push(i as u32);
                    }
                }
            } else {
                idx.extend(0..self.p.len() as u32);
            }
        }
        self.book("rebuild: migrant pairs, halo choice", Cat::Compute, t);
        Ok(())
    }

    /// Sends every particle whose nearest generator image (`targets`, one per particle) is
    /// another cell's, or another image of this one, to that cell (non-empty batches only),
    /// keeps the rest, and sorts and pairs them while the migrants travel.
    fn depart(&mut self, step: u64, targets: &[Target<D>], late: bool) -> Result<Departure<D>, String> {
        if targets.len() != self.p.len() {
            return Err(format!(
                "step {}, cell {}: {} migration targets for {} particles",
                self.step,
                self.id,
                targets.len(),
                self.p.len()
            ));
        }
        let t = self.stamp();
        let mut out: BTreeMap<usize, ParticleBatch<D>> = BTreeMap::new();
        let mut moves: Vec<(usize, usize, Vector<D>)> = Vec::new();
        // the particles that stay are compacted in place (most do), the leavers copied out
        let mut stays = vec![false; self.p.len()];
        let mut wrapped: Vec<(usize, Vector<D>)> = Vec::new();
        let (mut kv, mut kr, mut ke) = (Vec::new(), Vec::new(), Vec::new());
        let mut ks = Vec::new();
        {
            let (vh, rh, eh) = self.stepper.half_step();
            // at a step's end the particles are whole: the next drift starts from them
            let has_half = !late && vh.len() == self.p.len();
            let sh = if late { &[][..] } else { self.stepper.solid_half_step() };
            let s_half = |i: usize| sh.get(i).copied().or_else(|| self.p.solid.as_ref().map(|sf| sf.s[i]));
            let zero = Vector::<D>::zeros();
            for (i, target) in targets.iter().enumerate() {
                let half = has_half.then(|| (&vh[i], rh[i], eh[i]));
                let shift = target.shift(&self.domain);
                let moved = target.cell != self.id || shift != zero;
                if moved && !moves.iter().any(|(_, c, o)| *c == target.cell && *o == target.offset) {
                    // each way out is checked against the links when they come
                    moves.push((i, target.cell, target.offset));
                }
                if target.cell == self.id {
                    stays[i] = true;
                    if shift != zero {
                        wrapped.push((i, shift));
                    }
                    let (v, r, e) = half.unwrap_or((&self.p.v[i], self.p.rho[i], self.p.e[i]));
                    kv.push(*v);
                    kr.push(r);
                    ke.push(e);
                    if let Some(s) = s_half(i) {
                        ks.push(s);
                    }
                } else {
                    let b = out.entry(target.cell).or_default();
                    b.push_from(&self.p, i, &shift, half);
                    if let Some(s) = s_half(i) {
                        b.push_s_half(s);
                    }
                }
            }
        }
        for (b, batch) in out {
            self.send(b, Message::Migrate { step, batch })?;
        }
        for (i, shift) in wrapped {
            self.p.x[i] -= shift;
        }
        self.p.retain_mask(&stays);
        // the scratch a fresh store would not have: gradients zero, no correction matrices,
        // no hourglass fits (the next pre-pass recomputes them all)
        let n_kept = self.p.len();
        if let Some(g) = self.p.grad.as_mut() {
            g.clear(n_kept);
        }
        self.p.kcorr = None;
        if let Some(sf) = self.p.solid.as_mut() {
            sf.f_def.clear();
            sf.hg_sums.clear();
        }
        self.book("migrate: send", Cat::Exchange, t);
        // the particles that stay are sorted and paired while the migrants travel (their
        // pairs are added when they have arrived)
        let t = self.stamp();
        self.stepper.set_half_step(kv, kr, ke);
        if self.p.solid.is_some() {
            self.stepper.set_solid_half_step(ks);
        }
        self.stepper.invalidate();
        self.stepper
            .rebuild_start(&mut self.p)
            .map_err(|e| self.phys("rebuild", e))?;
        self.book("rebuild: kept pairs", Cat::Compute, t);
        Ok(Departure { n_kept, moves })
    }

    /// Full halos to every link, in the members chosen at the last rebuild (after its drift,
    /// or at the end of the last step), from the current state.
    fn send_full_halos(&mut self, step: u64) -> Result<(), String> {
        let t = self.stamp();
        let n_links = self.links.len();
        let shifts: Vec<Vector<D>> = self.links.iter().map(|l| l.shift(&self.domain)).collect();
        self.halos = vec![Halo::default(); n_links];
        self.halo_pairs = vec![Vec::new(); n_links];
        for (l, shift) in shifts.iter().enumerate() {
            let minus = -shift;
            let mut halo = Halo::<D>::default();
            for &i in &self.send_idx[l] {
                halo.push_from(&self.p, i as usize, &minus);
            }
            let msg = Message::HaloFull {
                step,
                offset: self.links[l].offset,
                halo,
            };
            self.deliver(self.links[l].peer, msg)?;
        }
        self.book("send full halos", Cat::Exchange, t);
        Ok(())
    }
}

/// A fault to inject for tests of the failure paths: `CSPH_INJECT_FAULT=fail:CELL:STEP` makes
/// cell CELL fail at step STEP as a physics error would; `die:CELL:STEP` ends the whole
/// process there at once (a rank that dies); `stale:CELL:STEP` makes cell CELL report its
/// pair list stale after the drift of step STEP (pipelined time step), so that the step is
/// redone. Unset or malformed: no fault.
struct Fault {
    die: bool,
    stale: bool,
    cell: usize,
    step: u64,
}

fn injected_fault() -> Option<&'static Fault> {
    static FAULT: std::sync::OnceLock<Option<Fault>> = std::sync::OnceLock::new();
    FAULT
        .get_or_init(|| {
            let v = std::env::var("CSPH_INJECT_FAULT").ok()?;
            let mut it = v.split(':');
            let (die, stale) = match it.next()? {
                "fail" => (false, false),
                "die" => (true, false),
                "stale" => (false, true),
                _ => return None,
            };
            let cell = it.next()?.parse().ok()?;
            let step = it.next()?.parse().ok()?;
            Some(Fault { die, stale, cell, step })
        })
        .as_ref()
}
