//! The time books of a cell: every phase is booked as compute, wait or exchange, in wall
//! seconds or, on an emulated network, in virtual seconds (with the phase's trace event for
//! the first `trace_steps` steps).

use std::time::Instant;

use super::Cell;
use crate::message::TraceEvent;
use crate::transport::Transport;

/// Where a phase's time is booked.
#[derive(Clone, Copy, PartialEq, Eq)]
pub(super) enum Cat {
    Compute,
    Wait,
    Exchange,
}

/// When a phase started: wall clock, and the virtual clock when emulating.
#[derive(Clone, Copy)]
pub(super) struct Stamp {
    pub(super) wall: Instant,
    pub(super) vt: f64,
}

impl Cat {
    fn name(self) -> &'static str {
        match self {
            Cat::Compute => "compute",
            Cat::Wait => "wait",
            Cat::Exchange => "exchange",
        }
    }
}

impl<const D: usize, T> Cell<D, T>
where
    T: Transport<D>,
{
    /// The start of an interval. On virtual clocks it is the last charge (the end of the
    /// last interval, or a send since): the instructions in between are booked with this
    /// interval (see [`Self::book`]), and reading the thread's CPU clock here as well would
    /// cost a system call per interval (≈ 1 µs, the emulator's own cost, not the run's).
    /// Before any wait the clock is charged ([`Self::collect`]), so no other actor's CPU time
    /// on this thread is ever booked here.
    pub(super) fn stamp(&mut self) -> Stamp {
        let vt = match self.clock.as_ref() {
            Some(c) => c.now(),
            None => 0.0,
        };
        Stamp {
            wall: Instant::now(),
            vt,
        }
    }

    /// Books the interval from `start` to now as `name` in `cat`.
    pub(super) fn book(&mut self, name: &'static str, cat: Cat, start: Stamp) {
        let (ts_us, dur, booked) = match self.clock.as_mut() {
            Some(c) => {
                if cat != Cat::Wait {
                    c.charge();
                }
                let core_wait = c.take_core_wait();
                self.wait_s += core_wait;
                // the few instructions between the last interval and this one (and a send
                // made outside any interval) are booked with this interval, so that the
                // books add up to the clock's advance exactly
                let now = c.now();
                let booked = (now - self.booked_to.min(start.vt) - core_wait).max(0.0);
                self.booked_to = now;
                (start.vt * 1e6, (now - start.vt - core_wait).max(0.0), booked)
            }
            None => {
                let dur = (Instant::now() - start.wall).as_secs_f64();
                ((start.wall - self.epoch).as_secs_f64() * 1e6, dur, dur)
            }
        };
        match cat {
            Cat::Compute => self.compute_s += booked,
            Cat::Wait => self.wait_s += booked,
            Cat::Exchange => self.exchange_s += booked,
        }
        if self.step < self.trace_steps {
            self.trace.push(TraceEvent {
                name: name.into(),
                cat: cat.name().into(),
                ts_us,
                dur_us: dur * 1e6,
                step: self.step,
            });
        }
    }
}
