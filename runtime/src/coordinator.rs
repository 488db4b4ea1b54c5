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

use std::sync::Arc;
use std::time::Instant;

use csph_physics::Vector;
use csph_physics::boundary::Domain;
use csph_physics::diagnostics::Totals;
use csph_physics::stepper::FRAMES_ALL;

pub use crate::message::CoordinatorState;
pub use crate::report::{LoadRow, StepStat};

use crate::config::{BalanceLoad, BalanceMethod, DecompositionConfig, LateRebuild, Mode, ReplaceWeight};
use crate::emulate::ActorClock;
use crate::geometry::{balance_shifts, balance_shifts_extent, links_from_needs};
use crate::message::{EarlyReport, Message, StepCommand, StepReport, Topology};
use crate::placement;
use crate::probe::{ProbeSample, ProbeSpec};
use crate::transport::{Envelope, Receiver, Transport};
use crate::tree::Tree;

/// What the coordinator returns.
pub(crate) struct CoordOutcome<const D: usize> {
    pub state: CoordinatorState<D>,
    /// Rank of every cell at the end.
    pub rank_of: Vec<usize>,
    pub stats: Vec<StepStat>,
    pub latencies: Vec<f64>,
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
        }
    }

    fn me(&self) -> usize {
        self.n
    }

    fn send(&mut self, to: usize, msg: Message<D>) -> Result<(), String> {
        if let Some(c) = self.clock.as_mut() {
            // the message leaves after the work done so far
            c.charge();
        }
        self.transport
            .send(self.me(), to, msg)
            .map_err(|e| format!("coordinator: {e}"))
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
    async fn gather(&mut self, want: impl Fn(&Message<D>) -> bool) -> Result<Vec<Message<D>>, String> {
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
            let env = env.ok_or("coordinator: every cell has stopped")?;
            if let Message::Failed(why) = &env.msg {
                return Err(why.clone());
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
    fn send_down(&mut self, msg: &Message<D>) -> Result<(), String> {
        for c in self.tree.children(self.me()) {
            self.send(c, msg.clone())?;
        }
        Ok(())
    }

    pub async fn run(mut self) -> Result<CoordOutcome<D>, String> {
        match self.run_inner().await {
            Ok(o) => Ok(o),
            Err(e) => {
                self.abort(&e);
                Err(e)
            }
        }
    }

    async fn run_inner(&mut self) -> Result<CoordOutcome<D>, String> {
        let mut stats = Vec::new();
        let mut latencies = Vec::new();
        let mut cmd = match self.state.next.take() {
            Some(c) => c,
            None => StepCommand {
                step: 0,
                dt: 0.0,
                rebuild: true,
                generators: Some(self.state.generators.clone()),
                snapshot: None,
                checkpoint: false,
                want_totals: true,
                stop: false,
                placement: None,
                probe: !self.probes.is_empty(),
                redo: None,
                band_hint: None,
                frame_velocity: None,
                late: false,
            },
        };
        // a resumed run's writer gets the records so far first
        let old: Vec<(u32, Vec<f64>)> = self
            .state
            .probe_rows
            .iter()
            .enumerate()
            .flat_map(|(k, rows)| rows.iter().map(move |r| (k as u32, r.clone())))
            .collect();
        if !old.is_empty() {
            self.send(self.n + 1, Message::ProbeRows(old))?;
        }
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
                    .map_err(|e| format!("coordinator: {e}"))?;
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
                let mut early: Vec<EarlyReport> = self
                    .gather(|m| matches!(m, Message::Early(e) if e.step == step))
                    .await?
                    .into_iter()
                    .filter_map(|m| if let Message::Early(e) = m { Some(e) } else { None })
                    .collect();
                early.sort_unstable_by_key(|e| e.cell);
                if early.len() != self.n || early.iter().enumerate().any(|(c, e)| e.cell as usize != c) {
                    return Err(format!("step {step}: the early reports do not cover every cell once"));
                }
                let stale = !cmd.rebuild && early.iter().fold(0, |m, e| m | e.stale) == FRAMES_ALL;
                // the generators of this step, for its redo (the decision may move them)
                let gens_now = stale.then(|| self.state.generators.clone());
                self.state.t += cmd.dt;
                self.state.step = step;
                let votes = early.iter().map(|e| (e.dt, e.rebuild, e.rebuild2));
                let mut c = self.next_command(votes, &last_reports)?;
                c.redo = gens_now;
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
            let mut wall = t0.elapsed().as_secs_f64();
            if let Some(c) = &self.clock {
                let now = c.now();
                wall = now - vt_prev;
                vt_prev = now;
                let cells: Vec<(f64, f64, f64)> =
                    reports.iter().map(|r| (r.compute_s, r.wait_s, r.exchange_s)).collect();
                c.clocks()
                    .record_step(step, wall, cmd.rebuild || cmd.late || redo, &cells);
            }
            let mut st = StepStat {
                step,
                wall_s: wall,
                rebuild: cmd.rebuild || cmd.late || redo,
                late: cmd.late && !redo,
                ..Default::default()
            };
            for r in &reports {
                st.compute_sum_s += r.compute_s;
                st.compute_max_s = st.compute_max_s.max(r.compute_s);
                st.wait_sum_s += r.wait_s;
                st.exchange_sum_s += r.exchange_s;
                st.command_latency_max_s = st.command_latency_max_s.max(r.command_latency_s);
                latencies.push(r.command_latency_s);
            }
            stats.push(st);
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
            stats,
            latencies,
        })
    }

    /// Sends a step command to the cells (a re-placing one to every cell directly, where it
    /// is now) and, for a checkpoint when `with_meta`, the run state to the writer (a
    /// pipelined command leaves before the state is complete: its step's reports follow).
    fn issue(&mut self, cmd: &StepCommand<D>, with_meta: bool) -> Result<(), String> {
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
        let old_rank_of = match &cmd.placement {
            Some(pl) => {
                // later sends (links, the next commands) go to the new ranks; this
                // command still reaches each cell where it is now
                self.transport.apply_placement(cmd.step, pl);
                let old = std::mem::replace(&mut self.rank_of, pl.iter().map(|&r| r as usize).collect());
                Some(old)
            }
            None => None,
        };
        match &old_rank_of {
            Some(old) => {
                for (c, &rank) in old.iter().enumerate() {
                    if let Some(clock) = self.clock.as_mut() {
                        clock.charge();
                    }
                    self.transport
                        .send_to_rank(self.me(), c, rank, Message::Step(cmd.clone()))
                        .map_err(|e| format!("coordinator: {e}"))?;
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
    fn send_checkpoint_meta(&mut self, cmd: &StepCommand<D>) -> Result<(), String> {
        let mut st = self.state.clone();
        let mut next = cmd.clone();
        next.checkpoint = false;
        next.snapshot = None;
        // a resumed run starts from the cells' checkpoint frames, taken after any redo
        next.redo = None;
        st.next = Some(next);
        self.send(self.n + 1, Message::CheckpointMeta(Box::new(st)))
    }

    /// A rebuild step's rounds: the links drawn (on `gens`, or the current generators), the
    /// rebuild counted.
    async fn rebuild_round(&mut self, gens: Option<Vec<Vector<D>>>) -> Result<(), String> {
        let gens = gens.unwrap_or_else(|| self.state.generators.clone());
        self.draw_links(&gens).await?;
        if let Some(c) = self.clock.as_mut() {
            c.charge();
        }
        self.state.rebuilds += 1;
        Ok(())
    }

    /// The next command from the cells' `(dt candidate, failing skin-test frames one and two
    /// steps ahead)` in cell order (the limiter is the first cell with the smallest
    /// candidate), with its probe request.
    fn next_command(
        &mut self,
        votes: impl Iterator<Item = (f64, u8, u8)>,
        reports: &[StepReport<D>],
    ) -> Result<StepCommand<D>, String> {
        let (mut dt_cand, mut limiter, mut failing, mut failing2) = (f64::INFINITY, 0, 0u8, 0u8);
        for (c, (dt, rebuild, rebuild2)) in votes.enumerate() {
            if dt < dt_cand {
                (dt_cand, limiter) = (dt, c);
            }
            failing |= rebuild;
            failing2 |= rebuild2;
        }
        // the lists hold while one skin-test frame holds in every cell
        let any_rebuild = failing == FRAMES_ALL;
        let any_late = failing2 == FRAMES_ALL;
        let mut cmd = self.decide(dt_cand, limiter, any_rebuild, any_late, reports)?;
        cmd.probe = !cmd.stop && (0..self.probes.len()).any(|k| self.probe_due(k, self.state.t + cmd.dt));
        Ok(cmd)
    }

    /// The end-of-step reports of every cell, in cell order.
    async fn gather_reports(&mut self, step: u64) -> Result<Vec<StepReport<D>>, String> {
        let mut reports: Vec<StepReport<D>> = self
            .gather(|m| matches!(m, Message::Reports(r) if r.first().is_some_and(|r| r.step == step)))
            .await?
            .into_iter()
            .flat_map(|m| if let Message::Reports(r) = m { r } else { Vec::new() })
            .collect();
        // cell order, whatever the tree
        reports.sort_unstable_by_key(|r| r.cell);
        if reports.len() != self.n || reports.iter().enumerate().any(|(c, r)| r.cell as usize != c) {
            return Err(format!("step {step}: the reports do not cover every cell once"));
        }
        Ok(reports)
    }

    /// Rebuild steps: gathers the cells' h_max and their link needs for the command's band
    /// hint; where the exact band (`reach · h_max`) exceeds the hint, or there was none,
    /// broadcasts the band and gathers the needs again. Sends each cell its links (each need
    /// within the band, with its reverse).
    async fn draw_links(&mut self, gens: &[Vector<D>]) -> Result<(), String> {
        let geo = self.gather(|m| matches!(m, Message::Geometry(_))).await?;
        let mut h_of = vec![f64::NAN; self.n];
        let mut hints = Vec::new();
        let mut needs = Vec::new();
        for m in geo {
            if let Message::Geometry(g) = m {
                for (c, h) in g.h_max {
                    if let Some(slot) = h_of.get_mut(c as usize) {
                        *slot = h;
                    }
                }
                hints.push(g.hint);
                needs.extend(g.needs);
            }
        }
        if let Some(c) = h_of.iter().position(|h| h.is_nan()) {
            return Err(format!("coordinator: no smoothing length reported by cell {c}"));
        }
        let h_max = h_of.iter().cloned().fold(0.0, f64::max);
        let band = self.reach * h_max;
        let hint = hints
            .first()
            .copied()
            .flatten()
            .filter(|_| hints.windows(2).all(|w| w[0] == w[1]));
        if !hint.is_some_and(|b| band <= b) {
            tracing::debug!(
                step = self.state.step,
                band,
                ?hint,
                "no band hint, or short: a band round"
            );
            self.state.band_rounds += 1;
            self.send_down(&Message::Band(band))?;
            let got = self.gather(|m| matches!(m, Message::Needs(_))).await?;
            needs = got
                .into_iter()
                .flat_map(|m| match m {
                    Message::Needs(v) => v,
                    _ => Vec::new(),
                })
                .collect();
        }
        self.state.links = links_from_needs(gens, &needs, band, &self.domain);
        // who sends whom migrants: the cells' own migration paths
        let mut senders = vec![Vec::new(); self.n];
        for nd in needs.iter().filter(|nd| nd.migrates && nd.cell != nd.peer) {
            if let Some(s) = senders.get_mut(nd.peer as usize) {
                s.push(nd.cell);
            }
        }
        for s in &mut senders {
            s.sort_unstable();
            s.dedup();
        }
        // a cell's largest h after the migration: its own and its migrants', which come
        // along its links
        let h_after: Vec<f64> = self
            .state
            .links
            .iter()
            .enumerate()
            .map(|(c, links)| links.iter().map(|l| h_of[l.peer]).fold(h_of[c], f64::max))
            .collect();
        // each child gets the links of its subtree
        let kids = self.tree.children(self.me());
        let mut down: Vec<Vec<(u32, Topology<D>)>> = kids.clone().map(|_| Vec::new()).collect();
        for (c, links) in self.state.links.iter().enumerate() {
            let child = self
                .tree
                .child_towards(self.me(), c)
                .ok_or_else(|| format!("coordinator: cell {c} is not in the tree"))?;
            let topo = Topology {
                links: links.clone(),
                peer_h: links.iter().map(|l| h_after[l.peer]).collect(),
                own_h: h_after[c],
                senders: std::mem::take(&mut senders[c]),
            };
            down[child - kids.start].push((c as u32, topo));
        }
        for (child, v) in kids.zip(down) {
            self.send(child, Message::Topology(v))?;
        }
        Ok(())
    }

    /// Whether probe `k` records at time `t` (the single-cell driver's rule: its first
    /// record, every `every` after the last, and the end; never twice at one time).
    fn probe_due(&self, k: usize, t: f64) -> bool {
        let rows = &self.state.probe_rows[k];
        if rows.last().is_some_and(|r| r[0] == t) {
            return false;
        }
        rows.is_empty() || t >= self.state.probe_next[k] || t >= self.t_end * (1.0 - 1e-12)
    }

    /// Keeps, for every due probe, the best of the cells' candidates (in cell order: nearest
    /// the point, ties to the lower id) and sends the new records to the writer.
    fn record_probes(&mut self, reports: &[StepReport<D>]) -> Result<(), String> {
        if self.probes.is_empty() || reports.iter().all(|r| r.probes.is_empty()) {
            return Ok(());
        }
        let t = self.state.t;
        let mut rows = Vec::new();
        for k in 0..self.probes.len() {
            if !self.probe_due(k, t) {
                continue;
            }
            let mut best: Option<&ProbeSample> = None;
            for r in reports {
                if let Some(Some(s)) = r.probes.get(k)
                    && best.is_none_or(|b| s.better(b))
                {
                    best = Some(s);
                }
            }
            if let Some(b) = best {
                let mut row = Vec::with_capacity(b.values.len() + 1);
                row.push(t);
                row.extend(&b.values);
                self.state.probe_rows[k].push(row.clone());
                rows.push((k as u32, row));
            }
            self.state.probe_next[k] = t + self.probes[k].every;
        }
        if !rows.is_empty() {
            self.send(self.n + 1, Message::ProbeRows(rows))?;
        }
        Ok(())
    }

    /// Adds a step's reports to the window's flow, compute and time sums and keeps its
    /// totals.
    fn absorb(&mut self, reports: &[StepReport<D>]) {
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

    /// Adds a step's compute and total times to the window's sums.
    fn absorb_timings(&mut self, reports: &[StepReport<D>]) {
        let s = &mut self.state;
        for (c, r) in reports.iter().enumerate() {
            s.compute_acc[c] += r.compute_s;
            s.total_acc[c] += r.total_s;
            s.exchange_acc[c] += r.exchange_s;
            let w = &mut s.work_acc[c];
            w[0] += r.own_pairs as f64;
            w[1] += r.halo_pairs as f64;
            w[2] += r.n as f64;
        }
    }

    /// The next command, after step `state.step` ending at `state.t`: the step size from the
    /// cells' candidates (`dt_cand`, from cell `limiter`), a rebuild when some cell voted
    /// for one or the window ends, snapshots, checkpoints and the end. `reports` (the latest
    /// end-of-step reports) give the cells' extents and sizes for the balancer.
    fn decide(
        &mut self,
        dt_cand: f64,
        limiter: usize,
        any_rebuild: bool,
        any_late: bool,
        reports: &[StepReport<D>],
    ) -> Result<StepCommand<D>, String> {
        let late = if self.pipelined {
            self.config.late_rebuild
        } else {
            LateRebuild::Off
        };
        let late_ok = late != LateRebuild::Off;
        let any_late = any_late && late == LateRebuild::All;
        let n = self.n;
        let s = &mut self.state;
        let (t, t_end) = (s.t, self.t_end);
        let mut snapshot = None;
        if self.snapshot_every > 0.0 && t >= s.next_out - 1e-12 * t_end.max(1.0) {
            snapshot = Some(s.n_out);
            s.n_out += 1;
            s.next_out += self.snapshot_every;
        } else if self.snapshot_every <= 0.0 {
            s.next_out = f64::INFINITY;
        }
        let mut cmd = StepCommand {
            step: s.step + 1,
            dt: 0.0,
            rebuild: false,
            generators: None,
            snapshot,
            checkpoint: false,
            want_totals: true,
            stop: false,
            placement: None,
            probe: false,
            redo: None,
            band_hint: None,
            frame_velocity: None,
            late: false,
        };
        if t >= t_end * (1.0 - 1e-12) {
            cmd.stop = true;
            return Ok(cmd);
        }
        // a rebuild this step: a checkpoint's or a re-placement's (`forced`); at the latest at
        // this step's end: a generator move's (`moved`)
        let mut forced = false;
        let mut moved = false;
        let k = self.config.balance_every;
        // a window closes every K steps, or (with a trigger) early, after at least half of
        // them, once the cells' compute over it is that far out of balance
        let cmax = s.compute_acc.iter().cloned().fold(0.0, f64::max);
        let csum: f64 = s.compute_acc.iter().sum();
        let window = if self.config.balance_trigger > 0.0 {
            let open = s.step.saturating_sub(s.window_start);
            let early = open >= k.div_ceil(2) && csum > 0.0 && cmax * n as f64 > self.config.balance_trigger * csum;
            s.step > 0 && (open >= k || early)
        } else {
            s.step > 0 && s.step % k == 0
        };
        if window {
            s.window_start = s.step;
            let load = window_loads(
                self.config.balance_load,
                self.config.balance_weights,
                &s.compute_acc,
                &s.exchange_acc,
                &s.total_acc,
                &s.work_acc,
            );
            let mean = load.iter().sum::<f64>() / n as f64;
            let max = load.iter().cloned().fold(0.0, f64::max);
            let ranks = self.transport.ranks();
            let rank_load = placement::rank_loads(&s.compute_acc, &self.rank_of, ranks);
            let rmax = rank_load.iter().cloned().fold(0.0, f64::max);
            let rank_imbalance = if csum > 0.0 { rmax * ranks as f64 / csum } else { 1.0 };
            s.load_rows.push(LoadRow {
                rank_imbalance,
                moved: 0,
                step: s.step,
                time: t,
                load: load.clone(),
                compute_s: s.compute_acc.clone(),
                exchange_s: s.exchange_acc.clone(),
                work: s.work_acc.clone(),
                imbalance: if mean > 0.0 { max / mean } else { 1.0 },
                emulated_share: if cmax > 0.0 { csum / (n as f64 * cmax) } else { 1.0 },
            });
            if self.config.mode != Mode::Static {
                let sigma = if self.config.mode == Mode::Flow {
                    0.0
                } else {
                    self.config.sigma
                };
                let shifts = if self.config.mode == Mode::Balance && self.config.balance_method == BalanceMethod::Extent
                {
                    let radius: Vec<f64> = reports.iter().map(|r| r.radius).collect();
                    balance_shifts_extent(
                        &s.generators,
                        &s.links,
                        &load,
                        &s.flow_acc,
                        sigma,
                        self.config.balance_gain,
                        &radius,
                        &s.balance_prev,
                        self.config.balance_momentum,
                    )
                } else {
                    balance_shifts(
                        &s.generators,
                        &s.links,
                        &load,
                        &s.flow_acc,
                        sigma,
                        self.config.balance_gain,
                    )
                };
                let balancing: Vec<Vector<D>> = shifts
                    .iter()
                    .zip(&s.flow_acc)
                    .map(|(d, f)| d - f * (1.0 - sigma))
                    .collect();
                // from the generators the cells have: a move still waiting is superseded
                s.pending = Some(s.generators.iter().zip(&shifts).map(|(g, d)| g + d).collect());
                let since = s.pending_since.as_ref().map_or(s.step, |(k, _)| *k);
                s.pending_since = Some((since, balancing));
            }
            if let Some(threshold) = self.config.replace
                && ranks > 1
                && rmax > 0.0
                && reports.len() == n
            {
                // the cells' compute over the window (or their particles), on the
                // generators they will have
                let weight: Vec<f64> = match self.config.replace_by {
                    ReplaceWeight::Particles => reports.iter().map(|r| r.n as f64 + 1.0).collect(),
                    ReplaceWeight::Compute => s.compute_acc.clone(),
                };
                let old_max = placement::rank_loads(&weight, &self.rank_of, ranks)
                    .into_iter()
                    .fold(0.0, f64::max);
                let gens = s.pending.as_ref().unwrap_or(&s.generators);
                let new = placement::replace_cells(gens, &weight, ranks, &self.rank_of);
                let new_max = placement::rank_loads(&weight, &new, ranks)
                    .into_iter()
                    .fold(0.0, f64::max);
                if new != self.rank_of && new_max <= (1.0 - threshold) * old_max {
                    let moved = new.iter().zip(&self.rank_of).filter(|(a, b)| a != b).count();
                    if let Some(row) = s.load_rows.last_mut() {
                        row.moved = moved;
                    }
                    tracing::debug!(step = s.step, moved, old_max, new_max, "re-placing cells on ranks");
                    self.pending_placement = Some(new);
                    forced = true;
                }
            }
            s.compute_acc.iter_mut().for_each(|f| *f = 0.0);
            s.total_acc.iter_mut().for_each(|f| *f = 0.0);
            s.exchange_acc.iter_mut().for_each(|f| *f = 0.0);
            s.work_acc.iter_mut().for_each(|w| *w = [0.0; 3]);
        }
        // a generator move is applied at the next rebuild; it forces one at once, or (with
        // `balance_defer`) once it has waited that many steps
        if let Some((since, _)) = &s.pending_since
            && s.step >= since + self.config.balance_defer
        {
            moved = true;
        }
        let ce = self.config.checkpoint_every;
        if ce > 0 && s.step > 0 && s.step % ce == 0 {
            cmd.checkpoint = true;
            forced = true;
        }
        let mut dt = dt_cand.min(t_end - t);
        if s.next_out > t {
            dt = dt.min(s.next_out - t);
        }
        if dt.is_nan() || dt <= 1e-14 * t_end {
            return Err(format!(
                "time step collapsed to {dt:e} at step {}, t = {t:e} (cell {limiter})",
                s.step
            ));
        }
        cmd.dt = dt;
        // a rebuild the skin needs before this step, or that a checkpoint or a re-placement
        // needs, is taken now; one the skin needs before the step after, or a generator
        // move's, at this step's end where the scene allows (late rebuild)
        cmd.rebuild = any_rebuild || forced || (moved && !late_ok);
        // (never in the last step: nothing would use its list)
        let last = t + dt >= t_end * (1.0 - 1e-12);
        cmd.late = !cmd.rebuild && late_ok && !last && (any_late || moved);
        if cmd.rebuild || cmd.late {
            if let Some(g) = s.pending.take() {
                s.generators = g;
                // the extent balancer's second-order term (the other methods ignore it)
                if let Some((_, balancing)) = s.pending_since.take() {
                    s.balance_prev = balancing;
                }
                s.flow_acc.iter_mut().for_each(|f| *f = Vector::zeros());
            }
            cmd.generators = Some(s.generators.clone());
            if self.config.band_hint > 0.0 && s.h_max > 0.0 {
                cmd.band_hint = Some(self.config.band_hint * self.reach * s.h_max);
            }
            cmd.frame_velocity = s.frame_velocity;
            if cmd.rebuild {
                cmd.placement = self
                    .pending_placement
                    .take()
                    .map(|p| p.into_iter().map(|r| r as u32).collect());
            }
        }
        Ok(cmd)
    }
}

/// Each cell's load over a window: `L = t / t_total` from its summed compute, exchange and
/// total seconds (`t` = compute, or compute + exchange for [`BalanceLoad::Busy`]; 0 for a
/// cell that reported no time), or for [`BalanceLoad::Pairs`] its work
/// `own pairs + w_h halo pairs + w_n particles` over the cells' mean work.
fn window_loads(
    kind: BalanceLoad,
    weights: [f64; 2],
    compute: &[f64],
    exchange: &[f64],
    total: &[f64],
    work: &[[f64; 3]],
) -> Vec<f64> {
    let busy_share = |busy: f64, t: f64| if t > 0.0 { busy / t } else { 0.0 };
    match kind {
        BalanceLoad::Pairs => {
            let w: Vec<f64> = work
                .iter()
                .map(|[own, halo, n]| own + weights[0] * halo + weights[1] * n)
                .collect();
            let mean = w.iter().sum::<f64>() / w.len().max(1) as f64;
            w.iter().map(|&x| if mean > 0.0 { x / mean } else { 0.0 }).collect()
        }
        BalanceLoad::Busy => compute
            .iter()
            .zip(exchange)
            .zip(total)
            .map(|((&c, &e), &t)| busy_share(c + e, t))
            .collect(),
        BalanceLoad::Compute => compute.iter().zip(total).map(|(&c, &t)| busy_share(c, t)).collect(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Two cells with the same compute, one with three times the other's exchange: balanced
    /// on compute they look equal; on busy time the one with more exchange is the heavier,
    /// by exactly its extra exchange.
    #[test]
    fn the_busy_load_counts_the_exchange_and_the_compute_load_does_not() {
        let (compute, exchange, total) = ([0.8, 0.8, 0.0], [0.05, 0.15, 0.0], [1.0, 1.0, 0.0]);
        let work = [[0.0; 3]; 3];
        let c = window_loads(BalanceLoad::Compute, [1.0, 1.0], &compute, &exchange, &total, &work);
        let b = window_loads(BalanceLoad::Busy, [1.0, 1.0], &compute, &exchange, &total, &work);
        assert_eq!(c, vec![0.8, 0.8, 0.0]);
        assert!((b[0] - 0.85).abs() < 1e-15 && (b[1] - 0.95).abs() < 1e-15, "{b:?}");
        // a cell that reported no time (empty, or not yet stepped) has no load
        assert_eq!(b[2], 0.0);
    }

    /// The pairs load weighs halo pairs and particles against own pairs, ignores the
    /// timings, and is relative to the cells' mean; an empty cell has none.
    #[test]
    fn the_pairs_load_counts_weighted_work_not_time() {
        let work = [[100.0, 20.0, 10.0], [60.0, 40.0, 30.0], [0.0; 3]];
        // timings that say the opposite are not read
        let (compute, exchange, total) = ([0.1, 0.9, 0.5], [0.0; 3], [1.0; 3]);
        let l = window_loads(BalanceLoad::Pairs, [0.5, 2.0], &compute, &exchange, &total, &work);
        // 100 + 10 + 20 = 130 and 60 + 20 + 60 = 140, mean (130 + 140 + 0) / 3 = 90
        for (got, want) in l.iter().zip([130.0 / 90.0, 140.0 / 90.0, 0.0]) {
            assert!((got - want).abs() < 1e-15, "{l:?}");
        }
    }
}
