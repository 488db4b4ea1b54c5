//! What the coordinator reports about a run, besides the particles: a row of `load.csv`
//! per balancing window ([`LoadRow`]) and the numbers of every step ([`StepStat`]). Plain
//! data, serde-serialisable (a checkpoint's [`crate::message::CoordinatorState`] keeps the
//! load rows); no actor depends on another through them.

use serde::{Deserialize, Serialize};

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
    /// max L / mean L.
    pub imbalance: f64,
    /// Σ compute / (N · max compute): the compute share of step time if every cell had its own
    /// core and a step lasted as long as the slowest cell's compute.
    pub emulated_share: f64,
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
