//! What the coordinator reports about a run, besides the particles: a row of `load.csv`
//! per balancing window ([`LoadRow`]) and the numbers of every step ([`StepStat`]). Plain
//! data, serde-serialisable (a checkpoint's [`crate::message::CoordinatorState`] keeps the
//! load rows); no actor depends on another through them.

use serde::{Deserialize, Serialize};

/// How a cell's halo exchanges went, summed over steps: the communication-overlap books.
///
/// For every exchange (a step's state halos, and the second-order gradient halos) the
/// communication time is from the cell's last halo send to the arrival of the last halo it
/// awaits (0 when that had arrived before the send was done); the hidden part is the time the
/// cell computed its own pairs within that span; the exposed wait is the part of it the cell
/// spent waiting for the halos (not the executor's delay in resuming the cell after the last
/// one arrived). Hidden + exposed make the communication time, less the exchange work (packing,
/// a rebuild's rounds) done between the sends and the wait. On real runs the clock is the wall clock (an arrival is when the transport
/// delivered the message: the sender's send locally, the receive under MPI); emulated, the
/// rank's virtual clock and the modelled arrival. The hidden fraction is `hidden / comm`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct OverlapBooks {
    /// Communication time, seconds.
    pub comm_s: f64,
    /// Of it, the time spent computing own pairs.
    pub hidden_s: f64,
    /// Time spent waiting for halos after the own pairs (the exposed communication).
    pub exposed_wait_s: f64,
    /// Time computing the own (inner) pairs.
    pub inner_s: f64,
    /// Time computing the own–halo (boundary) pairs.
    pub boundary_s: f64,
    /// Exchanges counted.
    pub exchanges: u64,
}

impl OverlapBooks {
    /// The sum of two books.
    pub fn add(&self, o: &OverlapBooks) -> OverlapBooks {
        OverlapBooks {
            comm_s: self.comm_s + o.comm_s,
            hidden_s: self.hidden_s + o.hidden_s,
            exposed_wait_s: self.exposed_wait_s + o.exposed_wait_s,
            inner_s: self.inner_s + o.inner_s,
            boundary_s: self.boundary_s + o.boundary_s,
            exchanges: self.exchanges + o.exchanges,
        }
    }

    /// `hidden / comm` (0 without communication time).
    pub fn hidden_fraction(&self) -> f64 {
        if self.comm_s > 0.0 {
            self.hidden_s / self.comm_s
        } else {
            0.0
        }
    }

    /// `inner / (inner + boundary)`: the share of the pair work that can hide communication.
    pub fn inner_fraction(&self) -> f64 {
        let w = self.inner_s + self.boundary_s;
        if w > 0.0 { self.inner_s / w } else { 0.0 }
    }
}

/// One row of `load.csv`: the load of every cell over a balancing window.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct LoadRow {
    /// Step at which the window ended.
    pub step: u64,
    /// Time.
    pub time: f64,
    /// `L_i = t_compute / t_total` per cell over the window.
    pub load: Vec<f64>,
    /// Compute seconds per cell over the window.
    pub compute_s: Vec<f64>,
    /// Exchange seconds per cell over the window.
    #[serde(default)]
    pub exchange_s: Vec<f64>,
    /// (own pairs, halo pairs, particles) per cell, summed over the window's steps.
    #[serde(default)]
    pub work: Vec<[f64; 3]>,
    /// Per cell: the window's communication-overlap books.
    #[serde(default)]
    pub overlap: Vec<OverlapBooks>,
    /// max L / mean L.
    pub imbalance: f64,
    /// The compute share: Σ compute seconds / (P · Σ step seconds) over the window's steps,
    /// the part of the cores' time spent computing, with P the emulated ranks (step seconds
    /// in virtual time: the emulator's own compute share over the same steps) or, on real
    /// ranks and threads, ranks × worker threads (wall seconds).
    #[serde(default)]
    pub compute_share: f64,
    /// Σ compute / (N · max compute) over the N cells: the compute share that load balance
    /// alone allows (every cell on its own core, a step as long as the slowest cell's compute,
    /// no communication): an upper bound of `compute_share` on one cell per core.
    #[serde(alias = "emulated_share")]
    pub balance_bound: f64,
    /// Steps in the window.
    #[serde(default)]
    pub steps: u64,
    /// Max / mean of the ranks' compute seconds over the window (1 on one rank).
    #[serde(default)]
    pub rank_imbalance: f64,
    /// Cells moved to another rank at this step (re-placement; 0 on one rank).
    #[serde(default)]
    pub moved: usize,
}

/// Per-step numbers the coordinator sees.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct StepStat {
    /// Step.
    pub step: u64,
    /// Wall seconds from broadcasting the command to the last report.
    pub wall_s: f64,
    /// Σ compute seconds over cells.
    pub compute_sum_s: f64,
    /// max compute seconds over cells.
    pub compute_max_s: f64,
    /// Σ wait seconds over cells.
    pub wait_sum_s: f64,
    /// Σ exchange seconds.
    pub exchange_sum_s: f64,
    /// Whether the step rebuilt (after its drift, in a redo, or at its end).
    pub rebuild: bool,
    /// Largest command latency (s) over cells.
    pub command_latency_max_s: f64,
    /// Whether it rebuilt at its end (a late rebuild that was not redone).
    pub late: bool,
}
