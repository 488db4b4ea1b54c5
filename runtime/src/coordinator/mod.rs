//! The coordinator actor: never holds particles; it reduces the cells' reports (time step,
//! rebuild vote, totals in cell-id order), draws the neighbour links on rebuild steps (from
//! the links the cells' particles need),
//! measures the load every K steps and moves the generators, and decides snapshots,
//! checkpoints and the end.
//!
//! With a pipelined time step it decides step n+1 from the cells' early reports of step n
//! (sent after their drift) and sends the command while they compute their forces; the
//! end-of-step reports (totals, probes, timings) follow and feed the next decisions one step
//! later. A step whose pair list turned out stale after the drift is redone as a rebuild step
//! before the next one ([`crate::message::StepCommand::redo`]).
//!
//! On an emulated network its clock is virtual: it advances to the arrival of the last
//! report and by the CPU time of its decisions; a step's `wall_s` is then the predicted step
//! time of the emulated machine, and each step's per-rank virtual times are recorded.
//!
//! The actor and its step loop are here; its policies are in submodules: `schedule` (the
//! step size, snapshots, checkpoints, the end, rebuild decisions, the pipelined time step
//! with its late rebuilds and redone steps), `balance` (the load windows, the balancing
//! decision, the generator moves), `replace` (re-placement of cells on ranks), `links` (a
//! rebuild's rounds: the links drawn from the cells' needs) and `probes` (probe records).
//! The data it reports and checkpoints ([`CoordinatorState`], [`LoadRow`], [`StepStat`])
//! are plain types of [`crate::message`] and [`crate::report`], re-exported here.

use std::sync::Arc;
use std::time::Instant;

use csph_physics::Vector;
use csph_physics::boundary::Domain;
use csph_physics::diagnostics::Totals;

pub use crate::message::CoordinatorState;
pub use crate::report::{LoadRow, StepStat};

use crate::config::DecompositionConfig;
use crate::emulate::ActorClock;
use crate::error::CoordinatorError;
use crate::message::{Message, StepCommand, StepReport};
use crate::probe::ProbeSpec;
use crate::stop::{Interrupt, StepPace, StopRule};
use crate::transport::{Envelope, Receiver, Transport};
use crate::tree::Tree;

mod balance;
mod links;
mod probes;
mod replace;
mod schedule;

/// What the coordinator returns.
pub(crate) struct CoordOutcome<const D: usize> {
    pub state: CoordinatorState<D>,
    /// Rank of every cell at the end.
    pub rank_of: Vec<usize>,
    pub latencies: Vec<f64>,
    /// Why the run stopped early with a checkpoint (`None`: it reached its end).
    pub interrupted: Option<Interrupt>,
}

pub(crate) struct Coordinator<const D: usize, T: Transport<D>> {
    pub n: usize,
    pub config: DecompositionConfig,
    pub domain: Domain<D>,
    pub reach: f64,
    pub t_end: f64,
    pub snapshot_every: f64,
    pub transport: Arc<T>,
    pub rx: T::Rx,
    pub state: CoordinatorState<D>,
    pending_msgs: Vec<Envelope<D>>,
    clock: Option<ActorClock>,
    /// Rank of every cell now.
    rank_of: Vec<usize>,
    /// A placement decided at a balancing step, applied at the next rebuild.
    pending_placement: Option<Vec<usize>>,
    /// The run's probes.
    probes: Vec<ProbeSpec<D>>,
    /// The combining tree to the cells.
    tree: Tree,
    /// The time step is pipelined (the scene's `method.pipelined_dt`): commands are decided
    /// from the cells' early reports; the tree must be flat.
    pub pipelined: bool,
    /// When to stop early with a checkpoint (signal, wall-clock budget).
    pub stop: Option<StopRule>,
    /// Recent step walls (the budget's margin).
    pace: StepPace,
    /// Why the run is stopping early.
    interrupted: Option<Interrupt>,
    /// When this job's part of the run started, and the wall seconds of the parts before.
    started: (Instant, f64),
    /// Bulk-synchronous exchange: the cells at each barrier `(step tag, phase)` so far.
    barriers: std::collections::HashMap<(u64, u8), usize>,
    /// The moving walls' work before this job (a resumed run's cells count theirs from 0).
    work_before: f64,
}

impl<const D: usize, T: Transport<D>> Coordinator<D, T> {
    #[allow(clippy::too_many_arguments)]
    pub fn new(
        config: DecompositionConfig,
        domain: Domain<D>,
        reach: f64,
        t_end: f64,
        snapshot_every: f64,
        transport: Arc<T>,
        rx: T::Rx,
        mut state: CoordinatorState<D>,
        rank_of: Vec<usize>,
        probes: Vec<ProbeSpec<D>>,
    ) -> Self {
        let clock = transport.virtual_clocks().map(|c| ActorClock::new(c, config.cells));
        // a resumed run places its cells afresh; a re-placement stored with the checkpoint's
        // next command refers to the old run's placement
        if let Some(next) = state.next.as_mut() {
            next.placement = None;
        }
        let state_wall = state.wall_s;
        let work_before = state.last_totals.map_or(0.0, |t| t.work);
        state.probe_next.resize(probes.len(), 0.0);
        state.probe_rows.resize(probes.len(), Vec::new());
        Coordinator {
            tree: Tree::new(config.cells, config.tree_fanout),
            probes,
            rank_of,
            pending_placement: None,
            n: config.cells,
            config,
            domain,
            reach,
            t_end,
            snapshot_every,
            transport,
            rx,
            state,
            pending_msgs: Vec::new(),
            clock,
            pipelined: false,
            stop: None,
            pace: StepPace::default(),
            interrupted: None,
            started: (Instant::now(), state_wall),
            barriers: std::collections::HashMap::new(),
            work_before,
        }
    }

    fn me(&self) -> usize {
        self.n
    }

    fn send(&mut self, to: usize, msg: Message<D>) -> Result<(), CoordinatorError> {
        if let Some(c) = self.clock.as_mut() {
            // the message leaves after the work done so far
            c.charge();
        }
        self.transport.send(self.me(), to, msg).map_err(CoordinatorError::from)
    }

    fn abort(&self, why: &str) {
        for c in 0..self.n + 2 {
            if c != self.me() {
                let _ = self.transport.send(self.me(), c, Message::Abort(why.to_string()));
            }
        }
        let _ = self.transport.release_hosts(self.me());
    }

    /// One message accepted by `want` from each of the coordinator's children in the tree,
    /// in child order.
    async fn gather(&mut self, want: impl Fn(&Message<D>) -> bool) -> Result<Vec<Message<D>>, CoordinatorError> {
        let kids = self.tree.children(self.me());
        let mut got: Vec<Option<Message<D>>> = kids.clone().map(|_| None).collect();
        let slot = |from: usize| kids.contains(&from).then(|| from - kids.start);
        let mut count = 0;
        let mut k = 0;
        while k < self.pending_msgs.len() {
            let env = &self.pending_msgs[k];
            match slot(env.from) {
                Some(i) if want(&env.msg) && got[i].is_none() => {
                    got[i] = Some(self.pending_msgs.remove(k).msg);
                    count += 1;
                }
                _ => k += 1,
            }
        }
        while count < got.len() {
            let env = self.rx.recv().await;
            if let Some(c) = self.clock.as_mut() {
                c.resume();
            }
            let env = env.ok_or(CoordinatorError::AllStopped)?;
            if let Message::Failed(why) = &env.msg {
                return Err(CoordinatorError::CellFailed(why.clone()));
            }
            if let Message::Barrier { step, phase } = env.msg {
                // bulk-synchronous exchange: released once every cell is there
                if let (Some(c), Some(at)) = (self.clock.as_mut(), env.arrival_vt) {
                    c.arrive(at);
                }
                let k = self.barriers.entry((step, phase)).or_insert(0);
                *k += 1;
                if *k == self.n {
                    self.barriers.remove(&(step, phase));
                    for c in 0..self.n {
                        self.send(c, Message::BarrierGo { step, phase })?;
                    }
                }
                continue;
            }
            match slot(env.from) {
                Some(i) if want(&env.msg) && got[i].is_none() => {
                    if let (Some(c), Some(at)) = (self.clock.as_mut(), env.arrival_vt) {
                        c.arrive(at);
                    }
                    got[i] = Some(env.msg);
                    count += 1;
                }
                _ => self.pending_msgs.push(env),
            }
        }
        Ok(got.into_iter().flatten().collect())
    }

    /// Sends `msg` to the coordinator's children in the tree.
    fn send_down(&mut self, msg: &Message<D>) -> Result<(), CoordinatorError> {
        for c in self.tree.children(self.me()) {
            self.send(c, msg.clone())?;
        }
        Ok(())
    }

    pub async fn run(mut self) -> Result<CoordOutcome<D>, CoordinatorError> {
        match self.run_inner().await {
            Ok(o) => Ok(o),
            Err(e) => {
                self.abort(&e.to_string());
                Err(e)
            }
        }
    }

    async fn run_inner(&mut self) -> Result<CoordOutcome<D>, CoordinatorError> {
        let mut latencies = Vec::new();
        let mut cmd = self.first_command();
        // a resumed run's writer gets the records so far first
        self.resend_probe_rows()?;
        if let Some(c) = self.clock.as_mut() {
            c.resume();
        }
        let mut vt_prev = 0.0;
        // pipelined time step: the command of the next step, decided from the early
        // reports and already sent
        let mut issued = false;
        let mut last_reports: Vec<StepReport<D>> = Vec::new();
        loop {
            let t0 = Instant::now();
            if !issued {
                self.issue(&cmd, true)?;
            }
            issued = false;
            if cmd.stop {
                self.send(self.n + 1, Message::Done)?;
                self.transport
                    .release_hosts(self.me())
                    .map_err(CoordinatorError::from)?;
                break;
            }
            if cmd.rebuild {
                self.rebuild_round(None).await?;
            }
            let step = cmd.step;
            // pipelined: decide the next step from the cells' reports after their drift, and
            // send it while they compute their forces
            let mut next = None;
            if self.pipelined && step > 0 {
                let c = self.decide_early(&cmd, &last_reports).await?;
                self.issue(&c, false)?;
                next = Some(c);
                issued = true;
            }
            if cmd.late {
                // the links of this step's late rebuild: the cells sent their geometry after
                // the drift and wait for the links at the step's end (on this step's
                // generators: the decision above may have moved them again)
                let gens = cmd.generators.clone();
                self.rebuild_round(gens).await?;
                self.state.late_rebuilds += 1;
            }
            let mut reports = self.gather_reports(step).await?;
            let redo = next.as_ref().is_some_and(|c| c.redo.is_some());
            if redo {
                // every cell takes the step again as a rebuild step; its first reports are
                // superseded (their timings still count: the work was done)
                tracing::debug!(step, "pair list stale after the drift: the step is redone");
                self.state.redos += 1;
                self.absorb_timings(&reports);
                // on the generators the cells redo it on (the decision may have moved them)
                let gens = next.as_ref().and_then(|c| c.redo.clone());
                self.rebuild_round(gens).await?;
                reports = self.gather_reports(step).await?;
            }
            let rebuilt = cmd.rebuild || cmd.late || redo;
            let wall = self.step_wall(t0, &mut vt_prev, step, rebuilt, &reports);
            let late = cmd.late && !redo;
            let stat = step_stat(step, wall, rebuilt, late, &reports, &mut latencies);
            self.state.step_stats.push(stat);
            self.pace.tick();
            match next {
                Some(c) => {
                    self.record_probes(&reports)?;
                    self.absorb(&reports);
                    if c.checkpoint {
                        self.send_checkpoint_meta(&c)?;
                    }
                    cmd = c;
                }
                None => {
                    if step > 0 {
                        self.state.t += cmd.dt;
                    }
                    self.state.step = step;
                    self.record_probes(&reports)?;
                    self.absorb(&reports);
                    cmd = self.next_command(reports.iter().map(|r| (r.dt, r.rebuild, 0)), &reports)?;
                }
            }
            last_reports = reports;
        }
        Ok(CoordOutcome {
            state: self.state.clone(),
            rank_of: self.rank_of.clone(),
            latencies,
            interrupted: self.interrupted,
        })
    }

    /// Sends a step command to the cells (a re-placing one to every cell directly, where it
    /// is now) and, for a checkpoint when `with_meta`, the run state to the writer (a
    /// pipelined command leaves before the state is complete: its step's reports follow).
    fn issue(&mut self, cmd: &StepCommand<D>, with_meta: bool) -> Result<(), CoordinatorError> {
        if let Some(c) = self.clock.as_mut() {
            // the commands leave after the decision's CPU time
            let before = c.now();
            c.charge();
            tracing::debug!(
                step = cmd.step,
                decision_cpu_us = (c.now() - before) * 1e6,
                "coordinator decision"
            );
        }
        // a re-placing command still reaches each cell where it is now
        match &self.apply_placement(cmd) {
            Some(old) => {
                for (c, &rank) in old.iter().enumerate() {
                    if let Some(clock) = self.clock.as_mut() {
                        clock.charge();
                    }
                    self.transport
                        .send_to_rank(self.me(), c, rank, Message::Step(cmd.clone()))
                        .map_err(CoordinatorError::from)?;
                }
            }
            None => self.send_down(&Message::Step(cmd.clone()))?,
        }
        if cmd.checkpoint && with_meta {
            self.send_checkpoint_meta(cmd)?;
        }
        Ok(())
    }

    /// The run state for a checkpoint taken before `cmd`, to the writer.
    fn send_checkpoint_meta(&mut self, cmd: &StepCommand<D>) -> Result<(), CoordinatorError> {
        let mut st = self.state.clone();
        st.wall_s = self.started.1 + self.started.0.elapsed().as_secs_f64();
        st.emulation = self.clock.as_ref().map(|c| c.clocks().report());
        let mut next = cmd.clone();
        next.checkpoint = false;
        next.stop = false;
        next.snapshot = None;
        // a resumed run starts from the cells' checkpoint frames, taken after any redo
        next.redo = None;
        st.next = Some(next);
        self.send(self.n + 1, Message::CheckpointMeta(Box::new(st)))
    }

    /// The end-of-step reports of every cell, in cell order.
    async fn gather_reports(&mut self, step: u64) -> Result<Vec<StepReport<D>>, CoordinatorError> {
        let mut reports: Vec<StepReport<D>> = self
            .gather(|m| matches!(m, Message::Reports(r) if r.first().is_some_and(|r| r.step == step)))
            .await?
            .into_iter()
            .flat_map(|m| if let Message::Reports(r) = m { r } else { Vec::new() })
            .collect();
        // cell order, whatever the tree
        reports.sort_unstable_by_key(|r| r.cell);
        if reports.len() != self.n || reports.iter().enumerate().any(|(c, r)| r.cell as usize != c) {
            return Err(CoordinatorError::IncompleteReports { step, early: false });
        }
        Ok(reports)
    }

    /// Adds a step's reports to the window's flow, compute and time sums and keeps its
    /// totals.
    fn absorb(&mut self, reports: &[StepReport<D>]) {
        let work_before = self.work_before;
        let s = &mut self.state;
        let mut totals: Option<Totals<D>> = None;
        for (c, r) in reports.iter().enumerate() {
            if let Some(t) = &r.totals {
                totals = Some(match totals {
                    Some(acc) => acc.add(t),
                    None => *t,
                });
            }
            s.flow_acc[c] += r.flow;
        }
        if let Some(t) = totals.as_mut() {
            t.work += work_before;
        }
        s.h_max = reports.iter().map(|r| r.h_max).fold(0.0, f64::max);
        // min and max are exact, so the reference velocity is the same for any decomposition
        let none = (
            Vector::<D>::repeat(f64::INFINITY),
            Vector::<D>::repeat(f64::NEG_INFINITY),
        );
        let (lo, hi) = reports
            .iter()
            .fold(none, |(lo, hi), r| (lo.inf(&r.v_range.0), hi.sup(&r.v_range.1)));
        s.frame_velocity = Some(csph_physics::stepper::mid_range(&lo, &hi));
        self.absorb_timings(reports);
        let s = &mut self.state;
        if totals.is_some() {
            s.last_totals = totals;
            if s.start_totals.is_none() {
                s.start_totals = totals;
            }
        }
    }

    /// The step's time: wall seconds since `t0`, or on an emulated network the virtual
    /// time since the last step's end (`vt_prev`, advanced), recorded with the cells'
    /// timings of the step.
    fn step_wall(&self, t0: Instant, vt_prev: &mut f64, step: u64, rebuilt: bool, reports: &[StepReport<D>]) -> f64 {
        let Some(c) = &self.clock else {
            return t0.elapsed().as_secs_f64();
        };
        let now = c.now();
        let wall = now - *vt_prev;
        *vt_prev = now;
        let cells: Vec<(f64, f64, f64)> = reports.iter().map(|r| (r.compute_s, r.wait_s, r.exchange_s)).collect();
        c.clocks().record_step(step, wall, rebuilt, &cells);
        wall
    }
}

/// The numbers of one step from its reports (each cell's command latency also added to
/// `latencies`).
fn step_stat<const D: usize>(
    step: u64,
    wall_s: f64,
    rebuild: bool,
    late: bool,
    reports: &[StepReport<D>],
    latencies: &mut Vec<f64>,
) -> StepStat {
    let mut st = StepStat {
        step,
        wall_s,
        rebuild,
        late,
        ..Default::default()
    };
    for r in reports {
        st.compute_sum_s += r.compute_s;
        st.compute_max_s = st.compute_max_s.max(r.compute_s);
        st.wait_sum_s += r.wait_s;
        st.exchange_sum_s += r.exchange_s;
        st.command_latency_max_s = st.command_latency_max_s.max(r.command_latency_s);
        latencies.push(r.command_latency_s);
    }
    st
}
