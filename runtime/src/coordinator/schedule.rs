//! The schedule: the step size from the cells' candidates, snapshots, checkpoints and the
//! end, the rebuild decisions (the skin's votes, the rebuilds that apply a generator move;
//! checkpoints and re-placements force none) and the pipelined time step
//! with its late rebuilds and redone steps.
//!
//! [`Coordinator::decide`] reads as the list of these policies, with the balancing window
//! ([`super::balance`]) and the re-placement ([`super::replace`]) in between.

use csph_physics::stepper::FRAMES_ALL;

use super::Coordinator;
use crate::config::LateRebuild;
use crate::error::CoordinatorError;
use crate::message::{EarlyReport, Message, StepCommand, StepReport};
use crate::timeline;
use crate::transport::Transport;

impl<const D: usize, T: Transport<D>> Coordinator<D, T> {
    /// The first command of the run: a resumed run's stored one, or else the initial pass
    /// (step 0: a rebuild on the starting generators, no time step).
    pub(super) fn first_command(&mut self) -> StepCommand<D> {
        match self.state.next.take() {
            Some(c) => c,
            None => StepCommand {
                rebuild: true,
                generators: Some(self.state.generators.clone()),
                probe: !self.probes.is_empty(),
                ..StepCommand::plain(0)
            },
        }
    }

    /// Pipelined time step: the next command, decided from the cells' early reports of
    /// `cmd`'s step (sent after their drift) and the end-of-step reports of the step before
    /// (`last_reports`). The time and the step count advance past `cmd`'s step first. When
    /// every cell's pair list turned out stale after the drift (and the step did not rebuild)
    /// the command carries the step's generators as [`StepCommand::redo`]: the cells redo the
    /// step as a rebuild step before taking the next one.
    pub(super) async fn decide_early(
        &mut self,
        cmd: &StepCommand<D>,
        last_reports: &[StepReport<D>],
    ) -> Result<StepCommand<D>, CoordinatorError> {
        let step = cmd.step;
        let mut early: Vec<EarlyReport> = self
            .gather(|m| matches!(m, Message::Early(e) if e.step == step))
            .await?
            .into_iter()
            .filter_map(|m| if let Message::Early(e) = m { Some(e) } else { None })
            .collect();
        early.sort_unstable_by_key(|e| e.cell);
        if early.len() != self.n || early.iter().enumerate().any(|(c, e)| e.cell as usize != c) {
            return Err(CoordinatorError::IncompleteReports { step, early: true });
        }
        let stale = !cmd.rebuild && early.iter().fold(0, |m, e| m | e.stale) == FRAMES_ALL;
        // the generators of this step, for its redo (the decision may move them)
        let gens_now = stale.then(|| self.state.generators.clone());
        self.state.t += cmd.dt;
        self.state.step = step;
        let votes = early.iter().map(|e| (e.dt, e.rebuild, e.rebuild2));
        let mut c = self.next_command(votes, last_reports)?;
        c.redo = gens_now;
        Ok(c)
    }

    /// The next command from the cells' `(dt candidate, failing skin-test frames one and two
    /// steps ahead)` in cell order (the limiter is the first cell with the smallest
    /// candidate), with its probe request.
    pub(super) fn next_command(
        &mut self,
        votes: impl Iterator<Item = (f64, u8, u8)>,
        reports: &[StepReport<D>],
    ) -> Result<StepCommand<D>, CoordinatorError> {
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

    /// The next command, after step `state.step` ending at `state.t`: the step size from the
    /// cells' candidates (`dt_cand`, from cell `limiter`), a rebuild when some cell voted
    /// for one (`any_rebuild` now, `any_late` before the step after) or the window ends,
    /// snapshots, checkpoints and the end. `reports` (the latest end-of-step reports) give
    /// the cells' extents and sizes for the balancer.
    fn decide(
        &mut self,
        dt_cand: f64,
        limiter: usize,
        any_rebuild: bool,
        any_late: bool,
        reports: &[StepReport<D>],
    ) -> Result<StepCommand<D>, CoordinatorError> {
        let mut cmd = StepCommand {
            snapshot: self.snapshot_due(),
            ..StepCommand::plain(self.state.step + 1)
        };
        if self.run_ends() {
            cmd.stop = true;
            return Ok(cmd);
        }
        // a rebuild at the latest at this step's end: a generator move's (`moved`). A
        // re-placement waits for the next rebuild that happens anyway, and a checkpoint
        // carries the cells' lists: neither where a cell runs nor whether the run
        // checkpoints changes when the lists are rebuilt (and so a number)
        if self.window_closes() {
            let window = self.close_window();
            self.move_generators(&window.load, reports);
            self.replace_cells(window.rank_compute_max, reports);
            self.reset_window();
        }
        let moved = self.generator_move_due();
        let interrupt = self.interrupt_due();
        cmd.checkpoint = self.checkpoint_due() || interrupt.is_some();
        cmd.dt = self.step_size(dt_cand, limiter)?;
        self.schedule_rebuild(&mut cmd, any_rebuild, any_late, moved);
        if let Some(why) = interrupt {
            // the checkpoint before this step, then the end: the resumed run takes this step
            tracing::info!(
                step = cmd.step,
                t = self.state.t,
                "{why} asked for a checkpoint: the run stops"
            );
            self.interrupted = Some(why);
            cmd.stop = true;
        }
        Ok(cmd)
    }

    /// The snapshot to take before the next step, if one is due at `state.t` (counted, and
    /// the next one scheduled); with no snapshot interval there is never one.
    fn snapshot_due(&mut self) -> Option<usize> {
        let s = &mut self.state;
        let (t, t_end) = (s.t, self.t_end);
        if self.snapshot_every > 0.0 && timeline::snapshot_is_due(t, s.next_out, t_end) {
            let k = s.n_out;
            s.n_out += 1;
            s.next_out += self.snapshot_every;
            Some(k)
        } else {
            if self.snapshot_every <= 0.0 {
                s.next_out = f64::INFINITY;
            }
            None
        }
    }

    /// Whether the run has reached its end time.
    fn run_ends(&self) -> bool {
        timeline::finished(self.state.t, self.t_end)
    }

    /// Why the run stops with a checkpoint before the next step, if it does ([`StopRule`]):
    /// at the first step boundary after a signal or at the budget's margin (a checkpoint
    /// carries the cells' lists, so it needs no rebuild and changes no number).
    ///
    /// [`StopRule`]: crate::stop::StopRule
    fn interrupt_due(&mut self) -> Option<crate::stop::Interrupt> {
        let rule = self.stop.as_ref()?;
        rule.check(&self.pace).filter(|_| self.state.step > 0)
    }

    /// Whether a checkpoint is due before the next step (every `checkpoint_every` steps).
    fn checkpoint_due(&self) -> bool {
        let (ce, step) = (self.config.checkpoint_every, self.state.step);
        ce > 0 && step > 0 && step % ce == 0
    }

    /// The next step's size: the smallest candidate `dt_cand`, shortened to end on the end
    /// time and on the next snapshot; an error when it collapses (cell `limiter` set it).
    fn step_size(&self, dt_cand: f64, limiter: usize) -> Result<f64, CoordinatorError> {
        let s = &self.state;
        let (t, t_end) = (s.t, self.t_end);
        let dt = timeline::step_size(t, dt_cand, t_end, s.next_out);
        if timeline::collapsed(dt, t_end) {
            return Err(CoordinatorError::Collapsed {
                dt,
                step: s.step,
                t,
                cell: limiter,
            });
        }
        Ok(dt)
    }

    /// The late-rebuild policy in force: the scene's, with a pipelined time step; off
    /// otherwise (a rebuild at a step's end needs the early reports).
    fn late_rebuild(&self) -> LateRebuild {
        if self.pipelined {
            self.config.late_rebuild
        } else {
            LateRebuild::Off
        }
    }

    /// When `cmd` rebuilds: a rebuild the skin needs before this step (`any_rebuild`), or
    /// that a checkpoint or a re-placement needs (`forced`), is taken now; one the skin needs
    /// before the step after (`any_late`), or a generator move's (`moved`), at this step's
    /// end where the scene allows (late rebuild; never in the last step: nothing would use
    /// its list), else now. A rebuilding command carries the generators (a pending move
    /// applied), the band hint, the reference velocity and, at once, a pending re-placement.
    fn schedule_rebuild(&mut self, cmd: &mut StepCommand<D>, any_rebuild: bool, any_late: bool, moved: bool) {
        let late = self.late_rebuild();
        let late_ok = late != LateRebuild::Off;
        let any_late = any_late && late == LateRebuild::All;
        cmd.rebuild = any_rebuild || (moved && !late_ok);
        let last = timeline::finished(self.state.t + cmd.dt, self.t_end);
        cmd.late = !cmd.rebuild && late_ok && !last && (any_late || moved);
        if !(cmd.rebuild || cmd.late) {
            return;
        }
        self.apply_generator_move();
        let s = &self.state;
        cmd.generators = Some(s.generators.clone());
        if self.config.band_hint > 0.0 && s.h_max > 0.0 {
            cmd.band_hint = Some(self.config.band_hint * self.reach * s.h_max);
        }
        cmd.frame_velocity = s.frame_velocity;
        if cmd.rebuild {
            cmd.placement = self.take_placement();
        }
    }
}
