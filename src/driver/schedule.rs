//! The time-step schedule of the single-cell loop: `dt = max_dt → step → (snapshot?)` until
//! `t_end`, with steps shortened to land on `t_end` and on every snapshot time. The runtime's
//! coordinator applies the same rules (tolerances included) to the cells' global minimum, so
//! both drivers take the same steps and write their snapshots at the same times.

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

    /// The index of the snapshot due at `t`, advancing to the next snapshot time; `None` when
    /// none is due.
    pub fn snapshot_due(&mut self, t: f64) -> Option<usize> {
        if t < self.next_out - 1e-12 * self.t_end.max(1.0) {
            return None;
        }
        let k = self.n_out;
        self.n_out += 1;
        self.next_out += self.every;
        Some(k)
    }

    /// Whether `t` has reached the end time.
    pub fn finished(&self, t: f64) -> bool {
        t >= self.t_end * (1.0 - 1e-12)
    }

    /// The step from `t` given the stepper's largest stable step `dt_max`: shortened to end
    /// on `t_end` and on the next snapshot time.
    pub fn step_size(&self, t: f64, dt_max: f64) -> f64 {
        dt_max.min(self.t_end - t).min(if self.next_out > t {
            self.next_out - t
        } else {
            f64::INFINITY
        })
    }

    /// Whether a step of `dt` means the time step collapsed (NaN, or below `1e-14 t_end`).
    pub fn collapsed(&self, dt: f64) -> bool {
        dt.is_nan() || dt <= 1e-14 * self.t_end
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
