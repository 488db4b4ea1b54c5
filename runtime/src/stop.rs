//! Stopping a run early with a checkpoint: on a signal (a batch scheduler's warning before
//! it kills a job) or before a wall-clock budget runs out. Both drivers hold a [`StopRule`]
//! and ask it at every step boundary; the run then writes a checkpoint, stops, and its
//! driver exits with [`EXIT_CHECKPOINTED`] ("checkpointed, resume me").
//!
//! The budget's safety margin is measured, not guessed: `3 ×` the slowest of the last
//! [`PACE_WINDOW`] steps (a step that started before the decision must still finish) plus
//! `2 ×` the last checkpoint's measured write time (or an estimate from its size before the
//! first one), plus [`MARGIN_FLOOR_S`] for the exit itself.

use std::collections::VecDeque;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::time::{Duration, Instant};

use serde::{Deserialize, Serialize};

/// Exit status of a run that stopped early and wrote a checkpoint to resume from (`EX_TEMPFAIL`
/// of `sysexits.h`: a temporary failure, the invoker is invited to retry): distinct from 0
/// (finished) and 1 (failed), so a job script can tell "resume me" from both.
pub const EXIT_CHECKPOINTED: u8 = 75;

/// Steps whose wall time the margin looks at (the slowest of them).
pub const PACE_WINDOW: usize = 16;

/// Fixed part of the budget's margin, seconds (process exit, final files).
pub const MARGIN_FLOOR_S: f64 = 1.0;

/// Estimated checkpoint write speed before one was measured, bytes per second (a slow
/// shared file system's; the measured time replaces it after the first checkpoint).
pub const CHECKPOINT_BYTES_PER_S: f64 = 50e6;

/// Why a run stopped early with a checkpoint.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Interrupt {
    /// A signal asked for it (SIGTERM, SIGUSR1 or the one configured).
    Signal,
    /// The wall-clock budget (`--time-limit`) would have run out before the next steps and a
    /// checkpoint.
    TimeLimit,
}

impl std::fmt::Display for Interrupt {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Interrupt::Signal => "a signal",
            Interrupt::TimeLimit => "the time limit",
        })
    }
}

/// When a run stops early: the flag a signal handler sets, and the wall-clock budget.
/// Cheap to clone (the flag and the measured checkpoint cost are shared).
#[derive(Clone, Debug)]
pub struct StopRule {
    signal: Arc<AtomicBool>,
    limit: Option<Duration>,
    started: Instant,
    /// Seconds (f64 bits) the last checkpoint took to write; 0: none yet.
    checkpoint_s: Arc<AtomicU64>,
    /// Bytes of a checkpoint, estimated (for the margin before the first one is written).
    checkpoint_bytes: f64,
}

impl StopRule {
    /// A rule with a wall-clock budget `limit` from now (`None`: only signals stop the run).
    pub fn new(limit: Option<Duration>) -> Self {
        StopRule {
            signal: Arc::new(AtomicBool::new(false)),
            limit,
            started: Instant::now(),
            checkpoint_s: Arc::new(AtomicU64::new(0)),
            checkpoint_bytes: 0.0,
        }
    }

    /// The flag a signal handler sets to ask for a checkpoint and a stop.
    pub fn signal_flag(&self) -> Arc<AtomicBool> {
        self.signal.clone()
    }

    /// Sets the estimated size of a checkpoint (bytes), for the margin before the first one.
    pub fn with_checkpoint_bytes(mut self, bytes: f64) -> Self {
        self.checkpoint_bytes = bytes;
        self
    }

    /// Records how long a checkpoint took to write.
    pub fn record_checkpoint(&self, seconds: f64) {
        self.checkpoint_s.store(seconds.to_bits(), Ordering::Relaxed);
    }

    /// Seconds a checkpoint takes: the last one measured, else the estimate from its size.
    pub fn checkpoint_cost_s(&self) -> f64 {
        let measured = f64::from_bits(self.checkpoint_s.load(Ordering::Relaxed));
        if measured > 0.0 {
            measured
        } else {
            self.checkpoint_bytes / CHECKPOINT_BYTES_PER_S
        }
    }

    /// Whether a signal asked for a stop.
    pub fn signalled(&self) -> bool {
        self.signal.load(Ordering::Relaxed)
    }

    /// The margin the budget keeps for the steps in flight and a checkpoint, seconds.
    pub fn margin_s(&self, pace: &StepPace) -> f64 {
        3.0 * pace.slowest_s() + 2.0 * self.checkpoint_cost_s() + MARGIN_FLOOR_S
    }

    /// Whether the budget, with `reserve` margins kept, runs out now.
    fn budget_spent(&self, pace: &StepPace, reserve: f64) -> bool {
        match self.limit {
            Some(limit) => self.started.elapsed().as_secs_f64() + reserve * self.margin_s(pace) >= limit.as_secs_f64(),
            None => false,
        }
    }

    /// At a step boundary: the reason to checkpoint and stop now, if any (a signal first).
    pub fn check(&self, pace: &StepPace) -> Option<Interrupt> {
        if self.signalled() {
            Some(Interrupt::Signal)
        } else if self.budget_spent(pace, 1.0) {
            Some(Interrupt::TimeLimit)
        } else {
            None
        }
    }
}

/// The wall times of the last [`PACE_WINDOW`] steps.
#[derive(Clone, Debug)]
pub struct StepPace {
    recent: VecDeque<f64>,
    last: Instant,
}

impl Default for StepPace {
    fn default() -> Self {
        StepPace {
            recent: VecDeque::with_capacity(PACE_WINDOW),
            last: Instant::now(),
        }
    }
}

impl StepPace {
    /// A step ended now.
    pub fn tick(&mut self) {
        let now = Instant::now();
        if self.recent.len() == PACE_WINDOW {
            self.recent.pop_front();
        }
        self.recent.push_back((now - self.last).as_secs_f64());
        self.last = now;
    }

    /// The slowest recent step, seconds (0 before the first).
    pub fn slowest_s(&self) -> f64 {
        self.recent.iter().copied().fold(0.0, f64::max)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_signal_stops_at_once_and_a_budget_with_its_margin() {
        let rule = StopRule::new(Some(Duration::from_secs(3600)));
        let pace = StepPace::default();
        assert_eq!(rule.check(&pace), None);
        rule.signal_flag().store(true, Ordering::Relaxed);
        assert_eq!(rule.check(&pace), Some(Interrupt::Signal));
        // a budget shorter than the margin floor is spent at once
        let short = StopRule::new(Some(Duration::from_millis(500)));
        assert_eq!(short.check(&pace), Some(Interrupt::TimeLimit));
        // the margin grows with the slowest step and the checkpoint's cost
        let mut pace = StepPace::default();
        std::thread::sleep(Duration::from_millis(20));
        pace.tick();
        let r = StopRule::new(None).with_checkpoint_bytes(50e6);
        assert!((r.checkpoint_cost_s() - 1.0).abs() < 1e-12);
        let m = r.margin_s(&pace);
        assert!((3.0 * 0.02 + 2.0 + MARGIN_FLOOR_S..4.0).contains(&m), "{m}");
        r.record_checkpoint(0.25);
        assert!((r.checkpoint_cost_s() - 0.25).abs() < 1e-12);
    }
}
