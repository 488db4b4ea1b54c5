//! Load balancing: the window sums of the cells' timings and work, the close of a balancing
//! window (every K steps, or early on a trigger) with its row of `load.csv`, and the
//! balancer's generator move, decided at the close and applied at a later rebuild.

use csph_physics::Vector;

use super::Coordinator;
use crate::config::{BalanceLoad, BalanceMethod, Mode};
use crate::geometry::{balance_shifts, balance_shifts_extent};
use crate::message::StepReport;
use crate::placement;
use crate::report::LoadRow;
use crate::transport::Transport;

/// What a closed balancing window leaves for the decisions that follow it.
pub(super) struct Window {
    /// Each cell's load over the window ([`window_loads`]).
    pub load: Vec<f64>,
    /// The largest of the ranks' compute seconds over the window.
    pub rank_compute_max: f64,
}

impl<const D: usize, T: Transport<D>> Coordinator<D, T> {
    /// Adds a step's compute, total and exchange times and its work to the window's sums.
    pub(super) fn absorb_timings(&mut self, reports: &[StepReport<D>]) {
        let s = &mut self.state;
        for (c, r) in reports.iter().enumerate() {
            s.compute_acc[c] += r.compute_s;
            s.total_acc[c] += r.total_s;
            s.exchange_acc[c] += r.exchange_s;
            let w = &mut s.work_acc[c];
            w[0] += r.own_pairs as f64;
            w[1] += r.halo_pairs as f64;
            w[2] += r.n as f64;
            if s.overlap_acc.len() <= c {
                s.overlap_acc.resize(c + 1, Default::default());
            }
            s.overlap_acc[c] = s.overlap_acc[c].add(&r.overlap);
            s.overlap_total = s.overlap_total.add(&r.overlap);
        }
    }

    /// Whether a balancing window closes after step `state.step`: every K steps, or (with a
    /// trigger) early, after at least half of them, once the cells' compute over it is that
    /// far out of balance.
    pub(super) fn window_closes(&self) -> bool {
        let s = &self.state;
        let k = self.config.balance_every;
        if self.config.balance_trigger > 0.0 {
            let (cmax, csum) = compute_max_sum(&s.compute_acc);
            let open = s.step.saturating_sub(s.window_start);
            let early =
                open >= k.div_ceil(2) && csum > 0.0 && cmax * self.n as f64 > self.config.balance_trigger * csum;
            s.step > 0 && (open >= k || early)
        } else {
            s.step > 0 && s.step % k == 0
        }
    }

    /// Closes the balancing window at step `state.step`: the cells' loads over it and its
    /// row of `load.csv` (imbalance of the cells and of the ranks).
    pub(super) fn close_window(&mut self) -> Window {
        let n = self.n;
        let ranks = self.transport.ranks();
        let s = &mut self.state;
        let (cmax, csum) = compute_max_sum(&s.compute_acc);
        let from = s.window_start;
        s.window_start = s.step;
        // the window's step seconds (virtual on emulated ranks) and the cores they count on
        let (mut steps, mut seconds) = (0u64, 0.0);
        for st in s.step_stats.iter().rev().take_while(|st| st.step > from) {
            if st.step <= s.step {
                steps += 1;
                seconds += st.wall_s;
            }
        }
        let cores = if self.clock.is_some() {
            ranks
        } else {
            ranks * self.config.threads.max(1)
        };
        let compute_share = if seconds > 0.0 {
            csum / (cores as f64 * seconds)
        } else {
            0.0
        };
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
        let rank_load = placement::rank_loads(&s.compute_acc, &self.rank_of, ranks);
        let rmax = rank_load.iter().cloned().fold(0.0, f64::max);
        let rank_imbalance = if csum > 0.0 { rmax * ranks as f64 / csum } else { 1.0 };
        s.load_rows.push(LoadRow {
            rank_imbalance,
            moved: 0,
            step: s.step,
            time: s.t,
            load: load.clone(),
            compute_s: s.compute_acc.clone(),
            exchange_s: s.exchange_acc.clone(),
            work: s.work_acc.clone(),
            overlap: s.overlap_acc.clone(),
            imbalance: if mean > 0.0 { max / mean } else { 1.0 },
            compute_share,
            balance_bound: if cmax > 0.0 { csum / (n as f64 * cmax) } else { 1.0 },
            steps,
        });
        Window {
            load,
            rank_compute_max: rmax,
        }
    }

    /// The generator move of a closed window, from the cells' loads `load` (and, for the
    /// `extent` method, the cells' extents in `reports`): the matter's flow and the
    /// balancer's shifts (none in static mode). The move waits in `state.pending` for a
    /// rebuild; one still waiting is superseded, and keeps the step it was first decided at.
    pub(super) fn move_generators(&mut self, load: &[f64], reports: &[StepReport<D>]) {
        let mode = self.config.mode;
        if mode == Mode::Static {
            return;
        }
        let s = &mut self.state;
        let sigma = if mode == Mode::Flow { 0.0 } else { self.config.sigma };
        let shifts = if mode == Mode::Balance && self.config.balance_method == BalanceMethod::Extent {
            let radius: Vec<f64> = reports.iter().map(|r| r.radius).collect();
            balance_shifts_extent(
                &s.generators,
                &s.links,
                load,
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
                load,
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

    /// Starts the next window: the sums of the cells' timings and work back to zero.
    pub(super) fn reset_window(&mut self) {
        let s = &mut self.state;
        s.compute_acc.iter_mut().for_each(|f| *f = 0.0);
        s.total_acc.iter_mut().for_each(|f| *f = 0.0);
        s.exchange_acc.iter_mut().for_each(|f| *f = 0.0);
        s.work_acc.iter_mut().for_each(|w| *w = [0.0; 3]);
        s.overlap_acc.iter_mut().for_each(|o| *o = Default::default());
    }

    /// Whether a pending generator move must be applied by the next step's end: a move is
    /// applied at the next rebuild; it forces one at once, or (with `balance_defer`) once it
    /// has waited that many steps.
    pub(super) fn generator_move_due(&self) -> bool {
        self.state
            .pending_since
            .as_ref()
            .is_some_and(|(since, _)| self.state.step >= since + self.config.balance_defer)
    }

    /// Applies the pending generator move, if any (at a rebuild): the new generators, the
    /// balancing part of the move kept for the extent balancer's second-order term (the
    /// other methods ignore it), the flow sums back to zero.
    pub(super) fn apply_generator_move(&mut self) {
        let s = &mut self.state;
        if let Some(g) = s.pending.take() {
            s.generators = g;
            if let Some((_, balancing)) = s.pending_since.take() {
                s.balance_prev = balancing;
            }
            s.flow_acc.iter_mut().for_each(|f| *f = Vector::zeros());
        }
    }
}

/// The largest and the sum of the cells' compute seconds over a window.
fn compute_max_sum(compute: &[f64]) -> (f64, f64) {
    let cmax = compute.iter().cloned().fold(0.0, f64::max);
    let csum: f64 = compute.iter().sum();
    (cmax, csum)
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
