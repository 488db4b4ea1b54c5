//! Probe records: which probes are due, the best of the cells' candidates for each, and the
//! records sent to the writer.

use super::Coordinator;
use crate::error::CoordinatorError;
use crate::message::{Message, StepReport};
use crate::probe::ProbeSample;
use crate::transport::Transport;

impl<const D: usize, T: Transport<D>> Coordinator<D, T> {
    /// Sends a resumed run's probe records so far to the writer, before any new one.
    pub(super) fn resend_probe_rows(&mut self) -> Result<(), CoordinatorError> {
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
        Ok(())
    }

    /// Whether probe `k` records at time `t` (the single-cell driver's rule: its first
    /// record, every `every` after the last, and the end; never twice at one time).
    pub(super) fn probe_due(&self, k: usize, t: f64) -> bool {
        let rows = &self.state.probe_rows[k];
        if rows.last().is_some_and(|r| r[0] == t) {
            return false;
        }
        rows.is_empty() || t >= self.state.probe_next[k] || crate::timeline::finished(t, self.t_end)
    }

    /// Keeps, for every due probe, the best of the cells' candidates (in cell order: nearest
    /// the point, ties to the lower id) and sends the new records to the writer.
    pub(super) fn record_probes(&mut self, reports: &[StepReport<D>]) -> Result<(), CoordinatorError> {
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
}
