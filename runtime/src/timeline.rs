//! The time-step rules both drivers follow: steps shortened to land on the end time and on
//! every snapshot time, the same tolerances, the same collapse test. The single-cell driver
//! keeps its place in a [`Schedule`]; the runtime's coordinator keeps the same numbers in its
//! checkpointed state ([`crate::message::CoordinatorState`]) and applies the same functions
//! to the cells' global minimum, so both drivers take the same steps and write their
//! snapshots at the same times.

/// Relative tolerance on the end time and on snapshot times (of `max(t_end, 1)` for the
/// latter).
pub const TIME_TOLERANCE: f64 = 1e-12;

/// A step below this fraction of the end time is a collapsed time step.
pub const COLLAPSE_FRACTION: f64 = 1e-14;

/// Whether the snapshot scheduled at `next_out` is due at `t`.
#[inline]
pub fn snapshot_is_due(t: f64, next_out: f64, t_end: f64) -> bool {
    t >= next_out - TIME_TOLERANCE * t_end.max(1.0)
}

/// Whether `t` has reached the end time.
#[inline]
pub fn finished(t: f64, t_end: f64) -> bool {
    t >= t_end * (1.0 - TIME_TOLERANCE)
}

/// The step from `t` given the largest stable step `dt_max`: shortened to end on `t_end` and
/// on the next snapshot time `next_out` (when it lies ahead).
#[inline]
pub fn step_size(t: f64, dt_max: f64, t_end: f64, next_out: f64) -> f64 {
    let dt = dt_max.min(t_end - t);
    if next_out > t { dt.min(next_out - t) } else { dt }
}

/// Whether a step of `dt` means the time step collapsed (NaN, or at most
/// [`COLLAPSE_FRACTION`] of the end time).
#[inline]
pub fn collapsed(dt: f64, t_end: f64) -> bool {
    dt.is_nan() || dt <= COLLAPSE_FRACTION * t_end
}

/// Where a run stands against its end time and its snapshot times.
#[derive(Clone, Copy, Debug)]
pub struct Schedule {
    t_end: f64,
    every: f64,
    next_out: f64,
    n_out: usize,
}

impl Schedule {
    /// A schedule to `t_end` with a snapshot every `every` from t = 0 (none when `every` is
    /// not > 0).
    pub fn new(t_end: f64, every: f64) -> Self {
        Schedule {
            t_end,
            every,
            next_out: if every > 0.0 { 0.0 } else { f64::INFINITY },
            n_out: 0,
        }
    }

    /// A schedule taken up where a checkpoint left it: the next snapshot at `next_out`, with
    /// `n_out` written before.
    pub fn resume(t_end: f64, every: f64, next_out: f64, n_out: usize) -> Self {
        Schedule {
            t_end,
            every,
            next_out,
            n_out,
        }
    }

    /// The time of the next snapshot.
    pub fn next_out(&self) -> f64 {
        self.next_out
    }

    /// Snapshots decided so far.
    pub fn snapshots(&self) -> usize {
        self.n_out
    }

    /// The index of the snapshot due at `t`, advancing to the next snapshot time; `None` when
    /// none is due.
    pub fn snapshot_due(&mut self, t: f64) -> Option<usize> {
        if !snapshot_is_due(t, self.next_out, self.t_end) {
            return None;
        }
        let k = self.n_out;
        self.n_out += 1;
        self.next_out += self.every;
        Some(k)
    }

    /// Whether `t` has reached the end time.
    pub fn finished(&self, t: f64) -> bool {
        finished(t, self.t_end)
    }

    /// The step from `t` given the stepper's largest stable step `dt_max` ([`step_size`]).
    pub fn step_size(&self, t: f64, dt_max: f64) -> f64 {
        step_size(t, dt_max, self.t_end, self.next_out)
    }

    /// Whether a step of `dt` means the time step collapsed ([`collapsed`]).
    pub fn collapsed(&self, dt: f64) -> bool {
        collapsed(dt, self.t_end)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn steps_land_on_snapshot_times_and_the_end() {
        let mut s = Schedule::new(1.0, 0.4);
        assert_eq!(s.snapshot_due(0.0), Some(0));
        assert_eq!(s.snapshot_due(0.0), None);
        assert_eq!(s.step_size(0.0, 1.0), 0.4);
        assert_eq!(s.snapshot_due(0.4), Some(1));
        assert_eq!(s.step_size(0.5, 1.0), 0.8 - 0.5);
        assert_eq!(s.step_size(0.5, 0.1), 0.1);
        assert!(!s.finished(0.5) && s.finished(1.0));
        assert!(s.collapsed(f64::NAN) && s.collapsed(1e-15) && !s.collapsed(1e-3));
        let mut none = Schedule::new(1.0, 0.0);
        assert_eq!(none.snapshot_due(0.0), None);
        assert_eq!(none.step_size(0.5, 0.1), 0.1);
    }
}
