//! Re-placement of cells on ranks: decided at the close of a balancing window when moving
//! cells between ranks cuts the most loaded rank's load by the configured fraction, taken at
//! the next rebuild (one that happens anyway: forcing one would change the numbers), and
//! applied as the rebuild's command leaves.

use super::Coordinator;
use crate::config::ReplaceWeight;
use crate::message::{StepCommand, StepReport};
use crate::placement;
use crate::transport::Transport;

impl<const D: usize, T: Transport<D>> Coordinator<D, T> {
    /// The re-placement of a closed window (`config.replace`, on more than one rank, with
    /// some rank's compute `rank_compute_max` over it): the cells weighed by their compute
    /// over the window (or their particles, from `reports`), placed on the generators they
    /// will have. A placement that cuts the most loaded rank's weight by at least the
    /// threshold is kept for the next rebuild (and counted in the window's row of
    /// `load.csv`).
    pub(super) fn replace_cells(&mut self, rank_compute_max: f64, reports: &[StepReport<D>]) {
        let ranks = self.transport.ranks();
        let Some(threshold) = self.config.replace else {
            return;
        };
        if !(ranks > 1 && rank_compute_max > 0.0 && reports.len() == self.n) {
            return;
        }
        let s = &mut self.state;
        // the cells' compute over the window (or their particles), on the generators they
        // will have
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
        let better = new != self.rank_of && new_max <= (1.0 - threshold) * old_max;
        if !better {
            return;
        }
        let moved = new.iter().zip(&self.rank_of).filter(|(a, b)| a != b).count();
        if let Some(row) = s.load_rows.last_mut() {
            row.moved = moved;
        }
        tracing::debug!(step = s.step, moved, old_max, new_max, "re-placing cells on ranks");
        self.pending_placement = Some(new);
    }

    /// The pending re-placement, for a rebuild's command (ranks as sent to the cells).
    pub(super) fn take_placement(&mut self) -> Option<Vec<u32>> {
        self.pending_placement
            .take()
            .map(|p| p.into_iter().map(|r| r as u32).collect())
    }

    /// Applies `cmd`'s re-placement, if it has one, as the command leaves: later sends (the
    /// links, the next commands) go to the new ranks. Returns the ranks the cells are on
    /// until they receive it (where this command must reach them).
    pub(super) fn apply_placement(&mut self, cmd: &StepCommand<D>) -> Option<Vec<usize>> {
        let pl = cmd.placement.as_ref()?;
        self.transport.apply_placement(cmd.step, pl);
        Some(std::mem::replace(
            &mut self.rank_of,
            pl.iter().map(|&r| r as usize).collect(),
        ))
    }
}
